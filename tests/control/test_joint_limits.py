"""The joint_limits piece: the velocity damper's bounds, the QP and the closed-form baselines
(joint clamping) keeping them, and the closed loop on the packaged self_motion_limits scenario.

States: the circle's start grasp with each joint's range placed around it by hand (so that
some joints sit near a bound, one outside), the packaged robot's ranges elsewhere.
"""

from __future__ import annotations

import numpy as np
import pytest

from controller_states import assert_default_solver_solved_every_step
from mjspace.control import TaskModel, make_controller
from mjspace.control.pieces.joint_limits import JointPositionLimit, range_margin
from mjspace.scenario import load_scenario
from mjspace.scenario.settings import ControllerSettings
from mjspace.sim.factory import servo_model
from mjspace.sim.plant import Plant

TARGET = np.array([2.0, 0.0, 0.0])
TWIST = np.array([0.0, 0.3 * np.pi / 5, 0.0, 0.0, 0.0, 0.0])
QP = ("closed_chain", "manipulability", "rate_limit", "regularisation", "joint_limits")
BOUND_TOL = 1e-9  # [rad/s] a solver's round-off on a bound (DAQP: measured 0; clamping: exact by np.clip)


def _task(chain, theta0, method="qp", pieces=QP, room=None, **kw):
    """A task whose joint ranges put theta0 `room` [rad] (n,) below each upper bound, 1 rad above the lower."""
    task = TaskModel(chain, ControllerSettings(index="ms", method=method, pieces=pieces, **kw))
    room = np.full(chain.n, 1.0) if room is None else room
    task.joint_range = (theta0 - 1.0, theta0 + room)
    return task


def _terms(task, theta):
    return task.terms(np.zeros(3), np.eye(3), theta, TARGET, np.eye(3), TWIST)


def test_damper_bounds(chain, theta0):
    """g (lo + m - theta) / T <= thetadot <= g (hi - m - theta) / T (clipped into the rate limit in the
    QP): one period at the upper bound closes the fraction g of the room; a joint outside is sent back."""
    room = np.linspace(-0.01, 0.05, chain.n)  # joint 0 is 0.01 rad past its upper bound
    task = _task(chain, theta0, room=room, joint_limit_margin=0.002)
    piece = JointPositionLimit(task)
    lo, hi = piece.rate_bounds(_terms(task, theta0))
    s = task.settings
    k = s.joint_limit_gain / s.control_period
    assert np.allclose(hi, k * (room - 0.002), rtol=1e-12, atol=0)
    assert np.allclose(lo, k * (-1.0 + 0.002), rtol=1e-12, atol=0)
    qp = make_controller(task).problem(_terms(task, theta0))
    assert np.allclose(qp.ub[: chain.n], np.clip(hi, -s.rate_limit, s.rate_limit), rtol=1e-12, atol=0)
    assert np.all(qp.lb[: chain.n] == -s.rate_limit)  # 1 rad of room below: the rate limit binds
    inside = room - 0.002 > 0
    after = theta0 + s.control_period * hi  # one period at the bound
    assert np.all(after[inside] <= (theta0 + room - 0.002)[inside])
    assert np.allclose((after - theta0)[inside], s.joint_limit_gain * (room - 0.002)[inside])
    assert hi[0] < 0  # outside: back towards the range


def test_damper_bounds_the_heading(chain, theta0):
    """With the servos' model (pieces.servo_lag) the bounds are on the angle each joint heads for,
    y = theta + L (L the coupled chain's coast), less the heading's drift delta:
    g (lo + m - y) / T - delta <= thetadot <= g (hi - m - y) / T - delta, so one period at the upper
    bound closes the fraction g of y's room (y' = thetadot_cmd + delta)."""
    task = _task(chain, theta0, room=np.full(chain.n, 0.05))
    task.servo = servo_model(load_scenario("self_motion_limits"), Plant(chain.robot), task)
    task.servo.measure(np.zeros(chain.n))
    task.servo.commanded(np.linspace(0.3, -0.3, chain.n))
    task.servo.measure(np.linspace(-0.5, 0.5, chain.n))
    terms = _terms(task, theta0)
    L, drift = task.servo.coast(task.last_state, theta0), task.servo.drift(task.last_state, theta0)
    assert np.abs(L).max() > 1e-3  # [rad] the coast matters against 0.05 rad of room
    lo, hi = JointPositionLimit(task).rate_bounds(terms)
    k = task.settings.joint_limit_gain / task.settings.control_period
    assert np.allclose(hi, k * (0.05 - L) - drift, rtol=1e-12, atol=1e-15)
    assert np.allclose(lo, k * (-1.0 - L) - drift, rtol=1e-12, atol=1e-15)


@pytest.mark.parametrize("method, pieces", [("qp", QP), ("pi", ("closed_chain", "joint_limits")),
                                            ("gp", ("closed_chain", "null_space_gradient", "joint_limits"))])
def test_command_keeps_the_bounds(chain, theta0, method, pieces):
    """Each controller's command stays within the damper's bounds where its unlimited command
    does not (the QP by its bounds, the baselines by joint clamping), and the clamped baselines
    still meet the task (two joints held leave 12 free for the 12 task rows)."""
    free = _task(chain, theta0, method=method, pieces=pieces[:-1])
    u_free = make_controller(free)(_terms(free, theta0)).thetadot
    room = np.full(chain.n, 1.0)
    big = np.argsort(-u_free)[:2]  # the two joints moving fastest towards their upper bound
    room[big] = 0.2 * u_free[big] * free.settings.control_period  # room for a fifth of that
    task = _task(chain, theta0, method=method, pieces=pieces, room=room)
    t = _terms(task, theta0)
    lo, hi = JointPositionLimit(task).rate_bounds(t)
    assert np.any(u_free > hi)  # the limit matters here
    cmd = make_controller(task)(t)
    assert np.all(cmd.thetadot <= hi + BOUND_TOL) and np.all(cmd.thetadot >= lo - BOUND_TOL)
    if method != "qp":
        assert np.allclose(cmd.thetadot[big], hi[big])  # held at the bound
        assert cmd.equality_miss < 1e-9, cmd.equality_miss


def test_range_margin():
    th = np.array([0.0, 0.9, -1.2])
    assert np.allclose(range_margin(th, np.full(3, -1.0), np.full(3, 1.0)), [1.0, 0.1, -0.2])


@pytest.mark.slow
def test_closed_loop_stays_inside(run_cached):
    """self_motion_limits on the MuJoCo plant: every joint stays within +-2.5 rad (measured: right/joint7
    3.5e-8 rad inside), m^w still rises, 0 fallback steps, PASS; the same self-motion without the piece
    leaves the range (measured: right/joint7 to -2.90 rad)."""
    out = run_cached("self_motion_limits")
    s = out.summary
    assert s["verdict"] == "PASS", s["failed"]
    assert_default_solver_solved_every_step(s)
    assert s["joint_ranges"]["min_margin_rad"] >= 0.0, s["joint_ranges"]
    assert s["manipulability"]["mw"]["final_over_initial"] > MW_RISE, s["manipulability"]["mw"]
    free = run_cached("self_motion_limits", **{"controller.pieces": ()}).summary["joint_ranges"]
    assert free["min_margin_rad"] < -0.3, free


# Inside the range, none past it: measured 3.5e-8 rad inside with the coupled servo model (issue 15;
# the per-joint model left right/joint7 2.0e-6 rad past -2.5 rad, the plain damper 4.2e-6 rad)
MW_RISE = 1.10  # final / initial m^w: measured 1.134 (1.159 without the limit)
