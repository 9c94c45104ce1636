"""The bench's clock and its summary of samples: medians and p95 in microseconds."""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

__all__ = ["ns", "stats", "time_sequence"]

ns = time.perf_counter_ns


def stats(samples_ns: list[int] | np.ndarray) -> dict:
    """{"median_us", "p95_us", "n"} of samples in nanoseconds."""
    a = np.asarray(samples_ns, dtype=float) / 1e3
    return {"median_us": float(np.median(a)), "p95_us": float(np.percentile(a, 95)), "n": int(a.size)}


def time_sequence(fn: Callable[[Any], Any], items: Sequence[Any], repeats: int, warm: int = 20) -> list[int]:
    """fn(item) timed [ns] for every item, `repeats` passes in order, after `warm` untimed calls."""
    for it in items[:warm]:
        fn(it)
    out = []
    for _ in range(repeats):
        for it in items:
            t0 = ns()
            fn(it)
            out.append(ns() - t0)
    return out
