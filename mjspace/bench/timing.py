"""Timing one call over a sequence of inputs, as every `mjspace bench` measurement does."""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from typing import Any

__all__ = ["time_sequence"]


def time_sequence(fn: Callable[[Any], Any], items: Sequence, repeats: int, warm: int = 20) -> list[int]:
    """Wall time of fn(item) [ns] for every item, `repeats` passes, after `warm` untimed calls."""
    for it in items[:warm]:
        fn(it)
    out = []
    for _ in range(repeats):
        for it in items:
            t0 = time.perf_counter_ns()
            fn(it)
            out.append(time.perf_counter_ns() - t0)
    return out
