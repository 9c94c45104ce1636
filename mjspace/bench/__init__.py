"""`mjspace bench`: control-step and closed-loop benchmarks, measured side by side in one run."""

from .benchmarks import main, run_bench

__all__ = ["main", "run_bench"]
