"""Sweep throughput in runs per minute: the process pool and Ray, on 1 and 2 workers, side by side.

One small sweep (the circle, `duration` seconds, qp and pi, `points` runs) is run into a
fresh folder by each executor in turn, in one process, so the four figures are measured
under the same conditions (read their ratios: the machine is shared). "runs/min" counts
from the executor's start to the last row (a worker's first run includes its imports);
the executor's own start-up (Ray's ~5-10 s) is reported beside it.
"""

from __future__ import annotations

import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

from .driver import run_sweep
from .executors import LocalPool, RayExecutor
from .spec import sweep_from_dict

__all__ = ["measure_throughput", "format_throughput"]


def measure_throughput(
    points: int = 4,
    duration: float = 1.0,
    workers: tuple[int, ...] = (1, 2),
    ray: bool = True,
    say: Callable[[str], None] | None = None,
) -> dict[str, Any]:
    """{"config": {...}, "results": [{"executor", "workers", "runs", "busy_s", "start_s", "runs_per_min"}]}."""
    say = say or (lambda msg: None)
    spec = sweep_from_dict(
        {
            "base": "circle",
            "repeats": max(1, points // 2),
            "set": {"trajectory.duration": duration},
            "axes": {"controller.method": ["qp", "pi"]},
        }
    )
    n = len(spec.points)
    results: list[dict[str, Any]] = []
    configs: list[tuple[str, int]] = [("pool", w) for w in workers]
    if ray:
        try:
            import ray as _ray  # noqa: F401

            configs += [("ray", w) for w in workers]
        except ImportError:
            say('Ray is not installed (pip install -e ".[ray]"): pool only')
    for name, w in configs:
        with tempfile.TemporaryDirectory(prefix="mjspace-throughput-") as tmp:
            ex = LocalPool(w) if name == "pool" else RayExecutor(num_cpus=w)
            say(f"throughput: {n} runs of {duration:g} s on {name} x {w}")
            res = run_sweep(spec, Path(tmp), ex, logs=False)
            busy = res.wall_s - res.start_s
            results.append(
                {
                    "executor": name,
                    "workers": w,
                    "runs": res.ran,
                    "failed": res.failed,
                    "busy_s": busy,
                    "start_s": res.start_s,
                    "runs_per_min": 60.0 * res.ran / busy if busy > 0 and res.ran else None,
                }
            )
    base = {r["executor"]: r["runs_per_min"] for r in results if r["workers"] == workers[0]}
    for r in results:
        b = base.get(r["executor"])
        r["speedup_vs_1"] = r["runs_per_min"] / b if b and r["runs_per_min"] else None
    return {
        "config": {"runs": n, "duration_s": duration, "scenario": "circle", "controllers": ["qp", "pi"]},
        "results": results,
    }


def format_throughput(t: dict[str, Any]) -> str:
    c = t["config"]
    lines = [
        f"sweep throughput: {c['runs']} circle runs of {c['duration_s']:g} s (qp, pi) per configuration",
        "",
        "| executor | workers | runs | busy [s] | start-up [s] | runs/min | vs 1 worker |",
        "| --- | --- | --- | --- | --- | --- | --- |",
    ]
    for r in t["results"]:
        rate = f"{r['runs_per_min']:.2f}" if r["runs_per_min"] else "n/a"
        sp = f"{r['speedup_vs_1']:.2f}x" if r["speedup_vs_1"] else "n/a"
        lines.append(
            f"| {r['executor']} | {r['workers']} | {r['runs']} | {r['busy_s']:.1f} | {r['start_s']:.1f} | "
            f"{rate} | {sp} |"
        )
    return "\n".join(lines)
