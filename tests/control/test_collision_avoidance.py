"""The controller's geometry (mjspace.control.clearance) and the collision_avoidance piece: the
distance rows against finite differences of MuJoCo's distances along the motion the model
predicts, the damper's bounds, and the closed loop on the packaged circle_clearance scenario.

States: the circle's start grasp, perturbed (joints, base position and attitude; seeded) so
that no two boxes or capsules sit face to face (where the distance has no derivative), with
a sphere, a box and a capsule obstacle near the arms.
"""

from __future__ import annotations

import numpy as np
import pytest

from controller_states import assert_default_solver_solved_every_step
from mjspace.control import TaskModel, make_controller
from mjspace.control.clearance import Clearance, Obstacle
from mjspace.model.lie import so3_exp
from mjspace.scenario.settings import ControllerSettings
from mjspace.sim.plant import DEFAULT_MODEL

OBSTACLES = (
    Obstacle("sphere", (0.2,), (1.7, 0.75, 0.0)),
    Obstacle("box", (0.1, 0.2, 0.3), (0.5, -1.5, 0.5)),
    Obstacle("capsule", (0.1, 0.3), (-0.5, 1.5, 0.0)),
)
RANGE = 0.5  # [m] pairs checked by the finite differences: those closer than this
# Central differences of mj_geomDistance along the predicted motion (joints along thetadot, the
# base along Eq. 4's twist), 6 states, 197 pair-states within RANGE (some penetrating): max
# |fd - row . thetadot| [m/s] at h = 1e-4: 4.8e-8, 1e-5: 4.9e-10, 1e-6: 8.5e-10 -> h = 1e-5.
FD_STEP, FD_ATOL = 1e-5, 1e-8
PIECES = ("closed_chain", "manipulability", "rate_limit", "regularisation", "collision_avoidance")


@pytest.fixture(scope="module")
def clearance(chain, theta0):
    task = TaskModel(chain, ControllerSettings())
    c = Clearance(chain, DEFAULT_MODEL, OBSTACLES)
    c.set_state(task.eval.state(np.zeros(3), np.eye(3), theta0), theta0)
    c.choose_pairs()
    return task, c


def _perturbed(theta0, seed, k=6):
    rng = np.random.default_rng(seed)
    for _ in range(k):
        R = so3_exp(rng.normal(size=3) * 0.3)
        yield rng.normal(size=3) * 0.1, R, theta0 + rng.normal(size=theta0.size) * 0.2, rng.uniform(-0.5, 0.5, theta0.size)


def test_distance_rows_against_finite_differences(chain, theta0, clearance):
    task, c = clearance
    worst, count, penetrating = 0.0, 0, 0
    for p, R, th, thd in _perturbed(theta0, seed=5):
        st = task.eval.state(p, R, th)
        Hb, Hm = task.eval.momentum_matrices(st)
        xb = -np.linalg.solve(Hb, Hm @ thd)  # Eq. 4: the base twist of these joint rates

        def dist(h, p=p, R=R, th=th, thd=thd, xb=xb):
            s = task.eval.state(p + h * xb[:3], so3_exp(h * xb[3:]) @ R, th + h * thd)
            c.set_state(s, th + h * thd)
            return c.distances(RANGE)

        fd = (dist(FD_STEP) - dist(-FD_STEP)) / (2 * FD_STEP)
        c.set_state(st, th)
        d, A, _, _ = c.rows(st, RANGE)
        near = d < RANGE
        count, penetrating = count + near.sum(), penetrating + (d < 0).sum()
        worst = max(worst, np.abs(fd - A @ thd)[near].max())
    assert count > 100 and penetrating > 0, (count, penetrating)  # measured 197 and 8
    assert worst <= FD_ATOL, worst


def test_pairs_leave_out_only_what_touches_at_the_start(clearance):
    """Every pair on two bodies is checked unless closer than ADJACENT at the start grasp; the
    obstacles take part; no pair joins two geoms of one body."""
    _, c = clearance
    m = c.m
    names = [p.name for p in c.pairs]
    assert any(n.startswith("obstacle0 - ") for n in names) and any("obstacle2" in n for n in names)
    assert "base[0] - target" in names and "left/link4 - right/link4" in names
    assert all(m.geom_bodyid[p.g1] != m.geom_bodyid[p.g2] for p in c.pairs)
    assert len(set(names)) == len(names)  # unique: the summary keys its per-pair figures by name


def test_damper_bounds(chain, theta0):
    """A pair nearer than the detection distance gets -g max(d - margin, 0) / T; a far one no bound."""
    s = ControllerSettings(index="ms", pieces=PIECES)
    task = TaskModel(chain, s)
    c = Clearance(chain, DEFAULT_MODEL)
    st = task.eval.state(np.zeros(3), np.eye(3), theta0)
    c.set_state(st, theta0)
    c.choose_pairs()
    task.clearance = c
    ctrl = make_controller(task)
    t = task.terms(np.zeros(3), np.eye(3), theta0, [2.0, 0, 0], np.eye(3), np.zeros(6))
    qp = ctrl.problem(t)
    rows = ctrl.builder.layout.ineq["collision_avoidance"]
    c.set_state(st, theta0)
    d = c.distances(10.0)
    near = d < s.collision_detection_distance
    assert near.any() and (~near).any()
    want = -s.collision_gain * np.maximum(d[near] - s.collision_margin, 0.0) / s.control_period
    assert np.allclose(qp.l_in[rows][near], want, rtol=1e-12)
    assert np.all(np.isneginf(qp.l_in[rows][~near])) and np.all(np.isposinf(qp.u_in[rows]))
    assert np.all(qp.A_in[rows][~near] == 0.0)


@pytest.mark.slow
def test_closed_loop_keeps_every_pair_apart(run_cached):
    """circle_clearance on the MuJoCo plant: no checked pair comes closer than the 0.02 m margin
    less the servos' lag (measured 7.7 mm), none penetrates, OSQP solves every step, PASS; the same
    circle without the piece drives a link into the base (measured 0.32 m deep)."""
    out = run_cached("circle_clearance")
    s = out.summary
    assert s["verdict"] == "PASS", s["failed"]
    assert_default_solver_solved_every_step(s)
    assert 0.0 < s["clearance"]["min_m"] and s["clearance"]["min_m"] >= 0.02 - SERVO_LAG, s["clearance"]
    closest = out.result.trace.array("clearance_min")  # per step; the summary's per pair over the run
    assert closest.min() == s["clearance"]["min_m"] == min(s["clearance"]["pairs_min_m"].values())
    assert [c for c in s["validation"]["checks"] if c["key"] == "penetration"][0]["passed"] is True
    free = run_cached("circle_clearance", **{"controller.pieces": ()}).summary["clearance"]
    assert free["min_m"] < -0.2, free


SERVO_LAG = 0.015  # [m] how far past the margin the plant may carry a pair: measured 7.7 mm (gain 0.1; DAQP 8.9 mm)
