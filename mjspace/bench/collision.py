"""`mjspace bench`: what issue 15's collision avoidance costs, side by side on one sequence of states.

States: a closed loop of circle_clearance (logs off), recorded as its controller saw them, with the
plant's qpos of each step. On them, each a median over `repeats` passes:

- the control step with the collision_avoidance piece (circle_clearance's controller) and without it
  (the same pieces less that one, its own warm start along the states);
- the piece's geometry alone: the measured state into the controller's own MuJoCo model
  (mj_kinematics) and the distance rows at the detection distance (Clearance.set_state + rows);
- every run's clearance figures for the logs (Clearance.set_qpos + distances up to CLEARANCE_RANGE);
- how many pairs are checked, and how many are within reach of the rows and of the figures per step
  (the others are skipped by their bounding spheres).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from .timing import stats, time_sequence

__all__ = ["collision_costs", "collision_keys", "collision_rows"]


def collision_costs(duration: float, repeats: int) -> dict:
    """The timings above [us] and the pair counts, on `duration` [s] of circle_clearance."""
    import dataclasses

    from ..control import make_controller
    from ..control.clearance import CLEARANCE_RANGE
    from ..scenario.toml_io import load_scenario
    from ..sim.factory import build_simulation

    sc = load_scenario("circle_clearance")
    sc = dataclasses.replace(sc, trajectory=dataclasses.replace(sc.trajectory, duration=duration))
    sim = build_simulation(sc)
    states: list[tuple] = []
    qpos: list[np.ndarray] = []

    def record(inputs: tuple) -> None:
        states.append(tuple(np.array(x, copy=True) for x in inputs))
        qpos.append(sim.plant.data.qpos.copy())

    sim.run(on_step=record)
    task, c = sim.task, sim.task.clearance
    with_piece = make_controller(task)
    pieces = tuple(p for p in sc.controller.pieces if p != "collision_avoidance")
    plain = build_simulation(dataclasses.replace(sc, controller=dataclasses.replace(sc.controller, pieces=pieces)))
    without_piece = make_controller(plain.task)
    detect = task.settings.collision_detection_distance
    chain_states = [task.eval.state(s[0], s[1], s[2]) for s in states]

    def rows(k: int) -> None:
        c.set_state(chain_states[k], states[k][2])
        c.rows(chain_states[k], detect)

    def figures(k: int) -> None:
        c.set_qpos(qpos[k])
        c.distances(CLEARANCE_RANGE)

    steps = range(len(states))
    reach_rows, reach_figures = [], []
    for k in steps:
        c.set_state(chain_states[k], states[k][2])
        reach_rows.append(int(c.within(detect).sum()))
        c.set_qpos(qpos[k])
        reach_figures.append(int(c.within(CLEARANCE_RANGE).sum()))
    return {
        "states": len(states),
        "step_with_piece": stats(time_sequence(lambda s: with_piece(task.terms(*s)), states, repeats)),
        "step_without_piece": stats(time_sequence(lambda s: without_piece(plain.task.terms(*s)), states, repeats)),
        "geometry": stats(time_sequence(rows, list(steps), repeats)),
        "figures": stats(time_sequence(figures, list(steps), repeats)),
        "pairs": len(c.pairs),
        "pairs_rows_median": float(np.median(reach_rows)),
        "pairs_figures_median": float(np.median(reach_figures)),
    }


def collision_keys(r: dict) -> dict:
    """The bench's JSON keys for a collision_costs result."""
    with_us, without_us = r["step_with_piece"]["median_us"], r["step_without_piece"]["median_us"]
    return {
        "collision_step_median_us": with_us,
        "collision_step_without_piece_median_us": without_us,
        "collision_step_ratio": with_us / without_us,
        "collision_geometry_median_us": r["geometry"]["median_us"],
        "clearance_figures_median_us": r["figures"]["median_us"],
        "collision_pairs": r["pairs"],
        "collision_pairs_within_rows_median": r["pairs_rows_median"],
        "collision_pairs_within_figures_median": r["pairs_figures_median"],
    }


def collision_rows(r: dict, f: Callable[[float | None], str]) -> list[tuple[str, str, str]]:
    """The bench table's rows of the collision keys (f formats a figure)."""
    return [
        ("control step, circle_clearance (collision avoidance)", f(r["collision_step_median_us"]), ""),
        ("  the same without the piece", f(r["collision_step_without_piece_median_us"]), ""),
        ("  the piece's geometry (mj_kinematics, distances, rows)", f(r["collision_geometry_median_us"]), ""),
        ("clearance figures of the logs, per step", f(r["clearance_figures_median_us"]), ""),
    ]
