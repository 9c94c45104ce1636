"""States the controller tests share: the minimum-norm grasp of the circle's start (a closed chain,
base at the origin) asked for the circle's initial target twist, and nearby states along the
minimum-norm motion."""

from __future__ import annotations

import numpy as np

from mjspace.control import TaskModel
from mjspace.scenario.settings import ControllerSettings

TARGET = np.array([2.0, 0.0, 0.0])  # the circle's start [m]
TWIST = np.array([0.0, 0.3 * np.pi / 5, 0.0, 0.0, 0.0, 0.0])  # its initial target twist [m/s, rad/s]


def make_task(chain, pose="full", **kw):
    """A task model of the paper robot with m^s and controller settings `kw`."""
    return TaskModel(chain, ControllerSettings(index="ms", **kw), pose=pose)


def start_terms(task, theta, twist=TWIST, need_gradient=True):
    """Task terms at joint angles theta, base at the origin, asked for the circle's start."""
    return task.terms(np.zeros(3), np.eye(3), theta, TARGET, np.eye(3), twist, need_gradient)


def path(task, theta0, k=6, dt=0.01):
    """Nearby states: follow the minimum-norm rates for k control periods (kinematically)."""
    out, th = [], theta0.copy()
    for _ in range(k):
        t = start_terms(task, th)
        out.append(t)
        th = th + dt * (task.pinv(t) @ t.rhs)
    return out


def assert_default_solver_solved_every_step(summary: dict) -> None:
    """The run's QP was solved by the default solver (OSQP) with no capped or failed solve and no
    fallback step (issue 15: the limits hold only where a QP solution is commanded)."""
    from mjspace.scenario.settings import ControllerSettings

    solver = summary["parameters"]["controller"]["solver"]
    assert solver == ControllerSettings().solver == "osqp", solver
    sv = summary["solver"]
    assert (sv["capped_solves"], sv["failed_solves"], sv["fallback_steps"]) == (0, 0, 0), sv
