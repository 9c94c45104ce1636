"""States the controller tests share: the minimum-norm grasp of the circle's start (a closed chain,
base at the origin) asked for the circle's initial target twist, and nearby states along the
minimum-norm motion."""

from __future__ import annotations

import numpy as np

from mjspace.control import TaskModel
from mjspace.control.clearance import Obstacle
from mjspace.scenario.settings import ControllerSettings

TARGET = np.array([2.0, 0.0, 0.0])  # the circle's start [m]
TWIST = np.array([0.0, 0.3 * np.pi / 5, 0.0, 0.0, 0.0, 0.0])  # its initial target twist [m/s, rad/s]
# a floating box near the left arm, moving and turning (its three principal moments differ: it tumbles)
TUMBLING_BOX = Obstacle(
    "box",
    (0.1, 0.15, 0.2),
    (1.5, 0.9, 0.3),
    floating=True,
    velocity=(0.05, -0.1, 0.02),
    angular_velocity=(0.4, -0.2, 0.3),
    mass=3.0,
)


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


# The robot with and without obstacles in the plant (extra dofs change MuJoCo's factorisation
# order): measured 2.2e-15 rad on the joints after 0.2 s and 6.8e-14 on the momentum.
STATE_DIFF = 1e-12  # [rad, m]
MOM_DIFF = 1e-12  # [kg m/s, N m s]


def assert_obstacles_leave_the_robot_alone(plain, other, theta0, target=(2.0, 0.0, 0.0)) -> None:
    """Drive both plants (Plant, without and with obstacles) from rest at theta0 for 0.2 s at
    0.1 rad/s per joint; the robot's state, momentum and mass must agree to round-off."""
    for p in (plain, other):
        p.reset(theta0, np.asarray(target, dtype=float))  # at rest: zero momentum, then the servos start
        for _ in range(20):
            p.command(np.full(14, 0.1))
            p.step(20)
    a, b = plain.state(), other.state()
    np.testing.assert_allclose(b.theta, a.theta, rtol=0, atol=STATE_DIFF)
    np.testing.assert_allclose(b.base_pos, a.base_pos, rtol=0, atol=STATE_DIFF)
    np.testing.assert_allclose(other.momentum()[0], plain.momentum()[0], rtol=0, atol=MOM_DIFF)
    assert other.total_mass == plain.total_mass
