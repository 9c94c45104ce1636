"""The control step timed as the closed loop runs it: right after the plant's substeps of one
control period (the bench's other figures repeat a call with warm caches). Both steps, ours and
mink's, are timed this way, taking turns (bench._side_by_side), so that the in-loop comparison
has the same cache conditions on both sides (``*_after_plant_*`` keys)."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

__all__ = ["plant_between", "after_plant_rows"]


def plant_between() -> Callable[[], None]:
    """A callable that advances a private copy of the circle's plant by one control period (its
    RK4 substeps), as the closed loop does between two control steps."""
    import mujoco

    from ..scenario.toml_io import load_scenario
    from ..sim.factory import build_simulation

    sim = build_simulation(load_scenario("circle"))
    sim.reset()
    m, d, k = sim.plant.model, mujoco.MjData(sim.plant.model), sim.substeps
    q0, v0 = sim.plant.data.qpos.copy(), sim.plant.data.qvel.copy()
    d.qpos[:], d.qvel[:], d.ctrl[:] = q0, v0, sim.plant.data.ctrl

    def between() -> None:
        for _ in range(k):
            mujoco.mj_step(m, d)
        if not np.all(np.isfinite(d.qvel)):  # held at its first command the plant may run away: start over
            d.qpos[:], d.qvel[:] = q0, v0

    return between


def after_plant_rows(r: dict, f: Callable[..., str]) -> list[tuple[str, str, str]]:
    """The bench table's rows of these figures (r: run_bench's dict, f: its number format)."""
    rows = [("mink step after the plant's substeps", f(r["mink_step_after_plant_median_us"]), "")]
    rows.append(
        (
            "  our step after them, daqp / osqp",
            f(r["control_step_after_plant_daqp_median_us"]),
            f(r["control_step_after_plant_osqp_median_us"]),
        )
    )
    for s in ("daqp", "osqp"):
        rows.append(
            (
                f"  / mink's after them: bench / in the loop, {s}",
                f(r[f"ratio_to_mink_after_plant_{s}"], "x"),
                f(r[f"closed_loop_ratio_to_mink_after_plant_{s}"], "x"),
            )
        )
    return rows
