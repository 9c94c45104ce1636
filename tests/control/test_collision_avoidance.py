"""The controller's geometry (mjspace.control.clearance) and the collision_avoidance piece: the
distance rows against finite differences of MuJoCo's distances along the motion the model
predicts, the damper's bounds, and the closed loop on the packaged circle_clearance scenario.

States: the circle's start grasp, perturbed (joints, base position and attitude; seeded) so
that no two boxes or capsules sit face to face (where the distance has no derivative), with
a sphere, a box and a capsule obstacle near the arms.
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from controller_states import assert_default_solver_solved_every_step

from mjspace.control import TaskModel, make_controller
from mjspace.control.clearance import Clearance, Obstacle
from mjspace.control.pieces.collision_avoidance import LOOK_AHEAD, PATH, POOL, CollisionAvoidance
from mjspace.model.lie import so3_exp
from mjspace.scenario import load_scenario
from mjspace.scenario.settings import ControllerSettings
from mjspace.sim.factory import servo_model
from mjspace.sim.plant import DEFAULT_MODEL, Plant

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
        yield (
            rng.normal(size=3) * 0.1,
            R,
            theta0 + rng.normal(size=theta0.size) * 0.2,
            rng.uniform(-0.5, 0.5, theta0.size),
        )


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


def test_remembered_feature_rows_against_finite_differences(chain, theta0):
    """A remembered feature (pieces.collision_avoidance.Feature: a pair's witness plane and point fixed in
    their bodies at another state) at today's state: its plane distance's row against central
    differences of that distance along the predicted motion (joints along thetadot, the base by Eq. 4)."""
    s, task, c, _ = _avoiding_task(chain, theta0)
    piece = CollisionAvoidance(task)
    states = list(_perturbed(theta0, seed=9, k=4))
    worst, count = 0.0, 0
    for (pa, Ra, tha, _), (p, R, th, thd) in zip(states, states[1:]):
        sa = task.eval.state(pa, Ra, tha)
        c.set_state(sa, tha)
        d, _, _, w = c.rows(sa, RANGE)
        feats = list(piece._witnesses(np.flatnonzero(d < RANGE), d, w).values())
        st = task.eval.state(p, R, th)
        Hb, Hm = task.eval.momentum_matrices(st)
        xb = -np.linalg.solve(Hb, Hm @ thd)

        def plane(h, f, p=p, R=R, th=th, thd=thd, xb=xb):
            sh = task.eval.state(p + h * xb[:3], so3_exp(h * xb[3:]) @ R, th + h * thd)
            c.set_state(sh, th + h * thd)
            return piece._plane_row(sh, f)[0]

        for f in feats:
            fd = (plane(FD_STEP, f) - plane(-FD_STEP, f)) / (2 * FD_STEP)
            c.set_state(st, th)
            g, row, u = piece._plane_row(st, f)
            assert u == 0.0  # no floating obstacle
            worst, count = max(worst, abs(fd - row @ thd)), count + 1
    assert count > 50, count  # measured 97 features
    assert worst <= FD_ATOL, worst  # measured 5.8e-11 m/s (the distance rows' FD_STEP and budget)


def test_witnesses_are_each_pairs_own_arithmetic_bit_for_bit(chain, theta0):
    """The stacked pass that fixes every near pair's witness in its bodies (_witnesses) gives, to the
    last bit, what that pair's arithmetic alone gives (numpy's norm, R^T (p - x) and R^T n of one
    pair: the per-pair code it replaced), penetrating pairs included, so the runs stay the same."""
    _, task, c, _ = _avoiding_task(chain, theta0)
    piece = CollisionAvoidance(task)
    count = penetrating = 0
    for p, R, th, _ in _perturbed(theta0, seed=11):
        st = task.eval.state(p, R, th)
        c.set_state(st, th)
        d, _, _, w = c.rows(st, RANGE)
        near = np.flatnonzero(d < RANGE)
        got = piece._witnesses(near, d, w)
        for i in near.tolist():
            b1, b2 = int(c.m.geom_bodyid[c.pairs[i].g1]), int(c.m.geom_bodyid[c.pairs[i].g2])
            n = w[i, 3:] - w[i, :3]
            n = (n if d[i] >= 0 else -n) / float(np.linalg.norm(n))
            R1, R2 = c.d.xmat[b1].reshape(3, 3), c.d.xmat[b2].reshape(3, 3)
            f = got[i]
            assert (f.b1, f.b2) == (b1, b2)
            assert np.array_equal(f.p1, R1.T @ (w[i, :3] - c.d.xpos[b1]))
            assert np.array_equal(f.n, R1.T @ n)
            assert np.array_equal(f.p2, R2.T @ (w[i, 3:] - c.d.xpos[b2]))
            count, penetrating = count + 1, penetrating + (d[i] < 0)
    assert count > 100 and penetrating > 0, (count, penetrating)
    # a pair whose witness points coincide (touching) has no feature, and no warning is raised for it
    w[near[0], 3:] = w[near[0], :3]
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        got = piece._witnesses(near, d, w)
    assert int(near[0]) not in got and len(got) == len(near) - 1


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


def _avoiding_task(chain, theta0):
    """(settings, task with the piece's geometry model, that model, the start state) at the start grasp."""
    s = ControllerSettings(index="ms", pieces=PIECES)
    task = TaskModel(chain, s)
    c = Clearance(chain, DEFAULT_MODEL)
    st = task.eval.state(np.zeros(3), np.eye(3), theta0)
    c.set_state(st, theta0)
    c.choose_pairs()
    task.clearance = c
    return s, task, c, st


def _row_blocks(ctrl, c):
    """The piece's inequality rows: each pair's witness row, then its remembered feature's, then the
    POOL rows of the path."""
    rows = ctrl.builder.layout.ineq["collision_avoidance"]
    P = len(c.pairs)
    assert rows.stop - rows.start == 2 * P + POOL
    return (
        slice(rows.start, rows.start + P),
        slice(rows.start + P, rows.start + 2 * P),
        slice(rows.start + 2 * P, rows.stop),
    )


def test_damper_bounds(chain, theta0):
    """A pair nearer than the detection distance gets -g (d - margin) / T (without a servo model; inside
    the margin a return); a far one no bound."""
    s, task, c, st = _avoiding_task(chain, theta0)
    ctrl = make_controller(task)
    t = task.terms(np.zeros(3), np.eye(3), theta0, [2.0, 0, 0], np.eye(3), np.zeros(6))
    qp = ctrl.problem(t)
    rows, before, _ = _row_blocks(ctrl, c)
    assert np.all(np.isneginf(qp.l_in[before]))  # nothing remembered at the first step
    c.set_state(st, theta0)
    d = c.distances(10.0)
    near = d < s.collision_detection_distance
    assert near.any() and (~near).any()
    assert (d[near] < s.collision_margin).any()  # some inside the default 0.05 m: asked back out
    want = -s.collision_gain * (d[near] - s.collision_margin) / s.control_period
    assert np.allclose(qp.l_in[rows][near], want, rtol=1e-12)
    assert np.all(np.isneginf(qp.l_in[rows][~near])) and np.all(np.isposinf(qp.u_in[rows]))
    assert np.all(qp.A_in[rows][~near] == 0.0)


def _with_servo(task, rates):
    """The task with the paper plant's servo model (the factory's), the rates measured and the filters
    off them (one command issued)."""
    task.servo = servo_model(load_scenario("circle_clearance"), Plant(task.chain.robot), task)
    rng = np.random.default_rng(7)
    task.servo.measure(np.zeros(task.chain.n))
    task.servo.commanded(rng.uniform(-0.5, 0.5, task.chain.n))
    task.servo.measure(rates)
    return task.servo


def _moved(task, st, theta, dtheta):
    """The model's state with the joints turned by dtheta, the base moved by Eq. 4."""
    Hb, Hm = task.eval.momentum_matrices(st)
    xb = -np.linalg.solve(Hb, Hm @ dtheta)
    return task.eval.state(st.base_p + xb[:3], so3_exp(xb[3:]) @ st.base_R, theta + dtheta)


def test_damper_bounds_the_heading(chain, theta0):
    """With the servos' model (pieces.servo_lag) each pair's row is taken where the plant is heading
    (joints at theta + L, the base moved by Eq. 4): n . (J_2 - J_1) there, bound -g (d_h - margin) / T
    less the row times the heading's drift, asking for room back where d_h is inside."""
    s, task, c, st = _avoiding_task(chain, theta0)
    servo = _with_servo(task, np.random.default_rng(8).uniform(-0.5, 0.5, chain.n))
    ctrl = make_controller(task)
    qp = ctrl.problem(task.terms(np.zeros(3), np.eye(3), theta0, [2.0, 0, 0], np.eye(3), np.zeros(6)))
    rows, _, _ = _row_blocks(ctrl, c)
    L, drift = servo.coast(task.last_state, theta0), servo.drift(task.last_state, theta0)
    heading = _moved(task, st, theta0, L)
    c.set_state(heading, theta0 + L)
    d, A, _, _ = c.rows(heading, s.collision_detection_distance)
    c.set_state(st, theta0)
    d_now = c.distances(s.collision_detection_distance)
    near = d < s.collision_detection_distance
    assert np.abs(d - d_now)[near].max() > 1e-3  # the coast matters here [m]
    room = np.minimum(d, d_now)[near] - s.collision_margin  # the heading's or, nearer, the plant's now
    assert (d < d_now)[near].any() and (d > d_now)[near].any()  # both kinds here
    want = -s.collision_gain * room / s.control_period - A[near] @ drift
    assert np.allclose(qp.l_in[rows][near], want, rtol=1e-12, atol=1e-15)
    assert np.allclose(qp.A_in[rows][near][:, : chain.n], A[near], rtol=1e-12, atol=1e-15)


def _heading(task, c, servo, st, theta, detect):
    """Every pair's distance, row and witness (p2 in body 2's frame) at the heading, and the servo model's
    drift: what the piece's heading rows are made of, computed here from their definition."""
    L, drift = servo.coast(st, theta), servo.drift(st, theta)
    h = _moved(task, st, theta, L)
    c.set_state(h, theta + L)
    d, A, _, w = c.rows(h, detect)
    m = c.m
    b2 = m.geom_bodyid[[p.g2 for p in c.pairs]]
    p2 = np.einsum("kji,kj->ki", c.d.xmat[b2].reshape(-1, 3, 3), w[:, 3:] - c.d.xpos[b2])
    c.set_state(st, theta)
    return d, A, drift, p2


def test_heading_rows_take_in_their_measured_shortfall(chain, theta0):
    """Offset-free heading rows: at the next step each pair's bound gains what its distance fell short of
    the last step's row's prediction at the command then issued, y + (row . c + row . drift) T, over T;
    nothing where it did better. Two steps of the piece, the plant moved between them off the model's
    prediction (the joints by +-delta, seeded: some pairs short, some better), against the rows
    computed here."""
    misses = [_two_steps(chain, theta0, sign) for sign in (1.0, -1.0)]
    assert any((m > 1e-6).any() for m in misses) and any((m < -1e-6).any() for m in misses), misses


def _two_steps(chain, theta0, sign):
    from mjspace.control.pieces.collision_avoidance import JUMP

    s, task, c, _ = _avoiding_task(chain, theta0)
    rng = np.random.default_rng(11)
    servo = _with_servo(task, rng.uniform(-0.3, 0.3, chain.n))
    ctrl = make_controller(task)
    ctrl.problem(task.terms(np.zeros(3), np.eye(3), theta0, [2.0, 0, 0], np.eye(3), np.zeros(6)))
    detect, T, k = s.collision_detection_distance, s.control_period, s.collision_gain / s.control_period
    y1, A1, drift1, w1 = _heading(task, c, servo, task.last_state, theta0, detect)
    cmd = rng.uniform(-0.3, 0.3, chain.n)
    servo.commanded(cmd)
    theta1 = theta0 + servo.rates * T + sign * rng.normal(size=theta0.size) * 1e-2  # [rad] off the model
    servo.measure(servo.rates)
    qp = ctrl.problem(task.terms(np.zeros(3), np.eye(3), theta1, [2.0, 0, 0], np.eye(3), np.zeros(6)))
    rows, _, _ = _row_blocks(ctrl, c)
    y2, A2, drift2, w2 = _heading(task, c, servo, task.last_state, theta1, detect)
    d_now = c.distances(detect)
    both = (y1 < detect) & (y2 < detect) & (np.linalg.norm(w2 - w1, axis=1) <= JUMP)
    miss = y1 + (A1 @ cmd + A1 @ drift1) * T - y2  # [m] > 0: fell short of the prediction
    short = np.where(both, np.maximum(miss, 0.0), 0.0)
    near = y2 < detect
    want = -k * (np.minimum(y2, d_now) - s.collision_margin) - A2 @ drift2 + short / T
    assert np.allclose(qp.l_in[rows][near], want[near], rtol=1e-12, atol=1e-12)
    return miss[both]


def test_shortfall_is_the_prediction_missed_at_the_same_witness(chain, theta0):
    """The estimator both row kinds use (CollisionAvoidance._shortfall): per pair, what the last step's
    prediction d + (row . c + rate) T at the command then issued exceeds the distance measured now; zero
    where the distance did better, where the witness jumped (a point JUMP away in its body) or the pair
    had no prediction, and for a prediction not made at the last step."""
    from mjspace.control.pieces.collision_avoidance import JUMP, Feature, _Predicted

    s, task, _, _ = _avoiding_task(chain, theta0)
    _with_servo(task, np.zeros(chain.n))
    piece = CollisionAvoidance(task)
    task.servo.commanded(np.linspace(-0.2, 0.3, chain.n))
    c, T = task.servo.command, s.control_period
    rng = np.random.default_rng(12)
    P = 6
    row, rate, d0 = rng.normal(size=(P, chain.n)) * 0.1, rng.normal(size=P) * 1e-3, rng.uniform(0.02, 0.05, P)
    f = {i: Feature(1, 2, np.zeros(3), np.array([0.0, 0.0, 1.0]), np.array([0.1 * i, 0.0, 0.0]), 0) for i in range(P)}
    predicted = d0 + (row @ c + rate) * T
    now = predicted + np.array([-3e-5, 2e-5, -1e-6, -4e-5, 5e-5, -2e-5])  # [m] short, better, short, ...
    moved = dict(f)
    moved[3] = Feature(1, 2, np.zeros(3), f[3].n, f[3].p2 + [0.0, 1.5 * JUMP, 0.0], 0)  # pair 3's witness jumped
    del moved[5]  # pair 5 has no witness now
    piece._step = 8
    sent = _Predicted(7, d0, row, rate, {i: f[i] for i in range(5)})  # pair 5 had no prediction either
    got = piece._shortfall(sent, now, moved)
    assert np.allclose(got, [3e-5, 0.0, 1e-6, 0.0, 0.0, 0.0], rtol=1e-9, atol=1e-15), got
    stale = _Predicted(6, d0, row, rate, sent.features)
    assert not piece._shortfall(stale, now, moved).any()


def test_path_rows_against_finite_differences(chain, theta0):
    """The path's rows (pieces.collision_avoidance.PATH: the plant j periods on, the command held one
    period, then zero, as the servo model predicts it): each pair's distance there changes with the
    command c as row . c T, against central differences of MuJoCo's distance along the command's
    displacement (joints by R_j c, the base by Eq. 4); the POOL rows of the problem are those with the
    least room."""
    s, task, c, st = _avoiding_task(chain, theta0)
    servo = _with_servo(task, np.random.default_rng(9).uniform(-0.5, 0.5, chain.n))
    ctrl = make_controller(task)
    t = task.terms(np.zeros(3), np.eye(3), theta0, [2.0, 0, 0], np.eye(3), np.zeros(6))
    qp = ctrl.problem(t)
    _, _, path = _row_blocks(ctrl, c)
    cmd = np.random.default_rng(10).uniform(-0.5, 0.5, chain.n)
    free, response = servo.path(task.last_state, theta0, PATH)
    c.set_state(st, theta0)
    near = np.flatnonzero(c.distances(s.collision_detection_distance) < s.collision_margin + LOOK_AHEAD)
    assert near.size
    worst, rooms = 0.0, []
    for dtheta, R in zip(free, response):

        def dist(h, dtheta=dtheta, R=R):
            moved = dtheta + h * R @ cmd
            sh = _moved(task, st, theta0, moved)
            c.set_state(sh, theta0 + moved)
            return c.rows(sh, s.collision_detection_distance)

        d0, A0, _, _ = dist(0.0)
        fd = (dist(FD_STEP)[0] - dist(-FD_STEP)[0]) / (2 * FD_STEP)
        ok = near[d0[near] < s.collision_detection_distance]
        worst = max(worst, np.abs(fd[ok] - A0[ok] @ R @ cmd).max())
        rooms += list(d0[ok])
    assert worst <= FD_ATOL, worst
    used = np.isfinite(qp.l_in[path])
    assert used.sum() == min(POOL, len(rooms)) or used.sum() == POOL  # every slot that has a candidate
    k = s.collision_gain / s.control_period
    # each bound lets the path's distance close the fraction g of its room (none where it is inside)
    assert np.all(qp.l_in[path][used] <= 0.0)
    room = -qp.l_in[path][used] / k  # = max(d_p - margin, 0)
    assert np.all(room <= np.sort(np.maximum(np.array(rooms) - s.collision_margin, 0.0))[-1] + 1e-12)


@pytest.mark.slow
def test_closed_loop_keeps_every_pair_apart(run_cached):
    """circle_clearance on the MuJoCo plant: no checked pair comes closer than the 0.02 m margin (measured:
    20.048 mm, base[0] - left/link6; before the rows took in their measured shortfall 19.969 mm, 0.031 mm
    inside), none penetrates, OSQP solves every step, PASS; the same circle without the piece drives a
    link into the base (measured 0.32 m deep)."""
    out = run_cached("circle_clearance")
    s = out.summary
    assert s["verdict"] == "PASS", s["failed"]
    assert_default_solver_solved_every_step(s)
    assert s["clearance"]["min_m"] >= 0.02, s["clearance"]
    closest = out.result.trace.array("clearance_min")  # per step; the summary's per pair over the run
    assert closest.min() == s["clearance"]["min_m"] == min(s["clearance"]["pairs_min_m"].values())
    assert [c for c in s["validation"]["checks"] if c["key"] == "penetration"][0]["passed"] is True
    free = run_cached("circle_clearance", **{"controller.pieces": ()}).summary["clearance"]
    assert free["min_m"] < -0.2, free
