"""`mjspace bench`: the control step against the number of arms (1 to 4), and its fitted exponent."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from .timing import time_sequence

__all__ = ["arms_scaling", "arms_keys"]


def _median_us(ns: list[int]) -> float:
    return float(np.median(np.asarray(ns, dtype=float) / 1e3))


def arms_scaling(repeats: int, n_states: int, progress: Callable[[str], None] | None = None) -> dict:
    """Control step (QP, m^s, exact gradient, default solver) against the number of arms.

    Robots: Table 1's arm mounted 1, 2, 3 and 4 times around the base (robot.ring_robot; the
    three-arm one is the packaged three_arm). States: a random walk on the self-motion manifold
    from the minimum-norm grasp of the target at [2, 0, 0] m (steps of 0.02 rad along the null
    space of J, so the closed chain stays closed to second order), with the circle's initial
    target twist as the reference. The exponent k is the least-squares slope of log(time) on log(N).
    """
    from ..control import TaskModel, make_controller
    from ..model.ik import grasp_configuration
    from ..model.kinematics import ChainModel
    from ..robot.description import ring_robot
    from ..scenario.toml_io import load_scenario

    if progress is not None:
        progress("control step against the number of arms (1 to 4)")
    sc = load_scenario("circle")
    rng = np.random.default_rng(0)
    twist = np.array([0.0, 0.06 * np.pi, 0.0, 0.0, 0.0, 0.0])  # the circle's initial target twist [m/s]
    arms, step, model = [1, 2, 3, 4], [], []
    for N in arms:
        chain = ChainModel(ring_robot(N))
        theta0, _ = grasp_configuration(chain, (2.0, 0.0, 0.0))
        task = TaskModel(chain, sc.controller)
        ctrl = make_controller(task)
        states, theta = [], theta0.copy()
        for _ in range(n_states):
            J = task.terms(np.zeros(3), np.eye(3), theta, np.array([2.0, 0.0, 0.0]), np.eye(3), twist, False).J
            null = np.linalg.svd(J)[2][J.shape[0] :]  # rows: an orthonormal basis of the null space
            if len(null):
                move = rng.normal(size=len(null)) @ null
                theta = theta + 0.02 * move / np.abs(move).max()
            states.append((np.zeros(3), np.eye(3), theta.copy(), np.array([2.0, 0.0, 0.0]), np.eye(3), twist))
        full = lambda s, c=ctrl, t=task: c(t.terms(*s, True))  # noqa: E731
        terms_only = lambda s, t=task: t.terms(*s, False)  # noqa: E731
        step.append(_median_us(time_sequence(full, states, repeats)))
        model.append(_median_us(time_sequence(terms_only, states, repeats)))
    k = float(np.polyfit(np.log(arms), np.log(step), 1)[0])
    return {"n_arms": arms, "control_step_median_us": step, "model_median_us": model, "exponent": k}


def arms_keys(arms: dict) -> dict:
    """The bench's JSON keys for an arms_scaling result."""
    return {
        "arms_control_step_median_us": dict(zip(map(str, arms["n_arms"]), arms["control_step_median_us"])),
        "arms_model_median_us": dict(zip(map(str, arms["n_arms"]), arms["model_median_us"])),
        "arms_exponent": arms["exponent"],
    }
