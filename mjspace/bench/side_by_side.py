"""Steps timed side by side: several callables taking turns in short blocks, so that a machine
whose speed drifts slows all of them alike.

On the shared 2-core VM the bench runs on, the same step's median moved by 1.5 to 2x between
runs minutes apart at a load average below 1 (mink's step 155 to 305 us in three consecutive
bench runs, 2026-12-23): timed one after the other, two steps' ratio carried that drift. Taking
turns every `block` calls (the order rotated each block) puts every callable's samples in the
same stretches of time; each keeps its own sequence of items, so a warm-started solver still sees
its states in order.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from typing import Any

from .after_plant import plant_between
from .timing import ns, stats

__all__ = ["interleaved", "steps_side_by_side", "repeated"]


def interleaved(
    fns: Mapping[str, Callable[[Any], Any]],
    items: Sequence[Any],
    repeats: int,
    block: int = 10,
    before: Callable[[], None] | None = None,
    warm: int = 20,
) -> dict[str, list[int]]:
    """Each fn(item) timed [ns] for every item, `repeats` passes in order, the fns taking turns
    every `block` items (fn i starts the block's round on block k when i = k mod len(fns)).

    `before()` runs untimed before every call (e.g. the plant's substeps of one control period);
    every fn is first called on items[:warm] untimed. Returns the samples by name, in call order."""
    names = list(fns)
    for name in names:
        for it in items[:warm]:
            if before is not None:
                before()
            fns[name](it)
    out: dict[str, list[int]] = {name: [] for name in names}
    k = 0
    for _ in range(repeats):
        for start in range(0, len(items), block):
            chunk = items[start : start + block]
            for j in range(len(names)):
                name = names[(k + j) % len(names)]
                fn, samples = fns[name], out[name]
                for it in chunk:
                    if before is not None:
                        before()
                    t0 = ns()
                    fn(it)
                    samples.append(ns() - t0)
            k += 1
    return out


def steps_side_by_side(steps: dict, states: Sequence[Any], repeats: int, mink_step: Callable | None) -> dict:
    """The whole steps (name -> state -> command; and mink's, if any) timed taking turns
    (:func:`interleaved`): warm, and right after the plant's substeps of one
    control period (the loop's cache conditions). Returns stats by name: {"warm": ..., "after_plant": ...}."""
    fns = {**steps, **({"mink": mink_step} if mink_step is not None else {})}
    warm = interleaved(fns, states, repeats)
    loopish = {k: v for k, v in fns.items() if k != "numpy"}  # (the numpy evaluator's only figure is warm)
    after = interleaved(loopish, states, 1, before=plant_between())
    return {k: {"warm": stats(warm[k]), "after_plant": stats(after[k]) if k in after else None} for k in fns}


def repeated(step: Callable | None, n: int) -> list[int]:
    """n calls of step() [ns], one after another (e.g. mink's, just before and after a closed loop); [] if None."""
    return [] if step is None else interleaved({"step": step}, range(n), 1, warm=5)["step"]
