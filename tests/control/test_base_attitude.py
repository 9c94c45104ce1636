"""The base_attitude piece: its rows against the model and finite differences, its cost, and
the closed loop on the packaged circle_base_attitude scenario (MuJoCo plant, default solver).

States: the circle's start grasp, then random joint vectors near it and random base
attitudes (seeded), so the rows are taken away from the identity attitude too.
"""

from __future__ import annotations

import copy

import numpy as np
import pytest

from controller_states import assert_default_solver_solved_every_step
from mjspace.control import DaqpSolver, TaskModel, make_controller
from mjspace.control.pieces.base_attitude import (
    ANGLE_PATH,
    RATE_PATH,
    BaseAttitude,
    base_rate_rows,
    left_jacobian_inverse,
)
from mjspace.model.lie import quat_to_mat, so3_exp, so3_log
from mjspace.model.momentum import MomentumModel, base_twist_from_joint_rates
from mjspace.scenario import load_scenario, with_overrides
from mjspace.scenario.settings import ControllerSettings
from mjspace.sim.runner import execute

TARGET = np.array([2.0, 0.0, 0.0])  # the circle's start [m]
TWIST = np.array([0.0, 0.3 * np.pi / 5, 0.0, 0.0, 0.0, 0.0])
PIECES = ("closed_chain", "manipulability", "rate_limit", "regularisation", "base_attitude")
# A_w thetadot against Eq. 4 by the batched reference model (momentum.py), relative to |omega_b|;
# two implementations of the same sums: measured 1.7e-15.
MODEL_RTOL = 1e-12
# Central differences of the angle |log(exp(h [omega]x) R)| and of log(exp(h [omega]x) R);
# step study (max relative error, the rotation row / J_l^-1): h = 1e-4: 6.3e-10 / 3.9e-9,
# 1e-5: 2.5e-10 / 5.1e-11, 1e-6: 3.7e-9 / 6.2e-11 (round-off) -> h = 1e-5, 40x above.
FD_STEP, FD_RTOL = 1e-5, 1e-8
# The plant's joint rates over their 0.5 rad/s limit while the commands keep it: the servos' lag (the
# rate-limit piece bounds the commands only). Measured on circle_base_attitude after SETTLE: 1.17 (main
# before the offset-free rows), 1.10 with them.
RATE_OVERSHOOT = 1.25
# The commanded end-effector twist's part outside range(G_meas^T) (the welded grasp's twists, at the
# measured target attitude) [m/s, rad/s]: the relaxed problem asks only the closure feedback Lambda e_c
# there (pieces/closed_chain.py). Measured over the run: 6.3e-6 at worst (2.3e-7 median); with the rows
# at the goal attitude 2.7e-2 (3.6e-3 median), which the welds did not allow.
NONRIGID_TOL = 1e-4
SETTLE = 5  # control steps: the run starts with the reference's rates (0.145 rad/s at the base)
# The base rate the piece measures (Eq. 4, the controller's momentum model, at the measured joint rates)
# against the plant's (MuJoCo's base velocity): measured 1.3e-6 rad/s at worst over circle_base_attitude.
EQ4_TOL = 5e-6  # [rad/s]
# The servo model's angle one period on (the angle path's first row) against the plant: measured 1.8e-6
# rad rms, 4.2e-6 at worst over circle_base_attitude (c T moves it by up to 5e-4 rad).
ANGLE_ONE_PERIOD_TOL = 1e-5  # [rad]


def _states(theta0, k=6, seed=151):
    rng = np.random.default_rng(seed)
    for _ in range(k):
        R = so3_exp(rng.normal(size=3) * 0.6)
        yield R, theta0 + rng.normal(size=theta0.size) * 0.3, rng.uniform(-0.5, 0.5, theta0.size)


def test_rate_rows_are_eq_4(chain, theta0):
    """A_w thetadot is the angular part of the base twist that keeps the momentum zero (Eq. 4,
    by the batched model that the MuJoCo comparison of tests/model holds to 1e-12)."""
    task = TaskModel(chain, ControllerSettings(index="ms"))
    mom = MomentumModel(chain, include_target=True)
    worst = 0.0
    for R, th, thd in _states(theta0):
        t = task.terms(np.array([0.1, -0.2, 0.05]), R, th, TARGET, np.eye(3), TWIST, need_gradient=False)
        w = base_rate_rows(t) @ thd
        kin = chain.fk1(np.array([0.1, -0.2, 0.05]), R, th)
        want = base_twist_from_joint_rates(mom.matrices(kin), thd[None])[0, 3:]
        worst = max(worst, np.linalg.norm(w - want) / np.linalg.norm(want))
    assert worst <= MODEL_RTOL, worst


def test_rotation_row_is_the_rate_of_the_angle(chain, theta0):
    """The rotation row times thetadot is d|phi|/dt along the motion the rate rows predict, by
    central differences of the angle of exp(h [omega_b]x) R_b."""
    s = ControllerSettings(index="ms", base_rotation_limit=0.2, pieces=PIECES)
    task = TaskModel(chain, s)
    ctrl = make_controller(task)
    piece = next(p for p in ctrl.pieces if isinstance(p, BaseAttitude))
    piece.R0 = np.eye(3)
    row = ctrl.builder.layout.ineq["base_attitude"].start + 3
    worst = 0.0
    for R, th, thd in _states(theta0, seed=152):
        t = task.terms(np.zeros(3), R, th, TARGET, np.eye(3), TWIST)
        qp = ctrl.problem(t)
        got = qp.A_in[row, : chain.n] @ thd
        w = base_rate_rows(t) @ thd
        angle = lambda h, w=w, R=R: np.linalg.norm(so3_log(so3_exp(h * w) @ R))  # noqa: E731
        fd = (angle(FD_STEP) - angle(-FD_STEP)) / (2 * FD_STEP)
        worst = max(worst, abs(got - fd) / np.linalg.norm(w))
        # the damper's bound: g (phi_max - |phi|) / T (negative past the bound: a return)
        want_u = s.base_rotation_gain * (0.2 - angle(0.0)) / s.control_period
        assert qp.u_in[row] == pytest.approx(want_u, rel=1e-12)
    assert worst <= FD_RTOL, worst


def test_left_jacobian_inverse_against_finite_differences():
    """phidot = J_l(phi)^-1 omega for R = exp([phi]x): central differences of log(exp(h [omega]x) R)."""
    rng = np.random.default_rng(153)
    worst = 0.0
    for a in (1e-8, 1e-3, 0.5, 2.0, 3.0):
        phi = rng.normal(size=3)
        phi *= a / np.linalg.norm(phi)
        w = rng.normal(size=3)
        R = so3_exp(phi)
        fd = (so3_log(so3_exp(FD_STEP * w) @ R) - so3_log(so3_exp(-FD_STEP * w) @ R)) / (2 * FD_STEP)
        worst = max(worst, np.abs(left_jacobian_inverse(phi) @ w - fd).max() / np.abs(w).max())
    assert worst <= FD_RTOL, worst


def test_weight_lowers_the_base_rate(chain, theta0):
    """The cost 1/2 w |omega_b|^2: its auxiliary variables equal A_w thetadot at the solution, and
    a heavier weight turns the base less (the same state; the auxiliaries checked on DAQP's solution)."""
    rates = []
    for w in (0.0, 10.0, 1000.0):
        task = TaskModel(chain, ControllerSettings(index="ms", base_attitude_weight=w, pieces=PIECES))
        ctrl = make_controller(task)
        t = task.terms(np.zeros(3), np.eye(3), theta0, TARGET, np.eye(3), TWIST)
        cmd = ctrl(t)
        assert cmd.status in ("solved", "relaxed")
        omega = base_rate_rows(t) @ cmd.thetadot
        if w > 0:
            qp = ctrl.last_qp
            sol = DaqpSolver().solve(qp).x
            assert np.allclose(qp.block(sol, "omega_b"), base_rate_rows(t) @ sol[: chain.n], atol=1e-12)
        rates.append(np.linalg.norm(omega))
    assert rates[0] > rates[1] > rates[2], rates


def test_off_by_default(chain):
    """The packaged compositions do not name the piece, and at its defaults it bounds nothing."""
    s = ControllerSettings()
    assert "base_attitude" not in make_controller(TaskModel(chain, s)).pieces
    task = TaskModel(chain, ControllerSettings(pieces=PIECES))
    ctrl = make_controller(task)
    layout = ctrl.builder.layout.ineq["base_attitude"]
    t = task.terms(np.zeros(3), so3_exp(np.array([0.3, 0, 0])), np.zeros(chain.n), TARGET, np.eye(3), TWIST)
    qp = ctrl.problem(t)
    assert np.all(np.isinf(qp.l_in[layout])) and np.all(np.isinf(qp.u_in[layout]))


@pytest.mark.slow
def test_offset_free_rows_measure_the_plant(tmp_path):
    """The piece's bias is what the plant did beyond last step's prediction at the command it was given:
    at j = 1 the plant's own base rate (MuJoCo's) less the rate the rows predicted, the angle likewise
    (the servo model's angle one period on against the plant); it only tightens the bounds (the same
    rows without it are never tighter, and somewhere looser); and the corrected prediction is closer to
    the plant's base rate than the model's alone (the first 1.5 s of circle_base_attitude: a base-rate
    component within 2 % of its bound at every step)."""
    sc = with_overrides(load_scenario("circle_base_attitude"), **{"trajectory.duration": 1.5})
    steps: list[dict] = []

    def hook(sim):
        piece = next(p for p in sim.controller.pieces if isinstance(p, BaseAttitude))
        contribute = piece.contribute

        def recorded(terms, qp):
            fresh = not steps or steps[-1]["state"] is not piece.task.last_state
            before = piece.predicted if fresh else steps[-1]["before"]
            contribute(terms, qp)
            rows = qp.layout.ineq[piece.name]
            bias, plain = piece.bias, copy.deepcopy(qp)
            piece.bias = (np.zeros_like(bias[0]), np.zeros_like(bias[1]), 0.0)
            contribute(terms, plain)  # the same state's rows without the bias
            piece.bias = bias
            rec = dict(state=piece.task.last_state, before=before, bias=bias, command=piece.task.servo.command)
            rec.update(l=qp.l_in[rows].copy(), u=qp.u_in[rows].copy(), l0=plain.l_in[rows], u0=plain.u_in[rows])
            if fresh:
                steps.append(rec)
            else:
                steps[-1] = rec

        piece.contribute = recorded

    out = execute(sc, tmp_path / "run", mcap=False, rerun=False, setup=hook)
    assert out.summary["verdict"] == "PASS", out.summary["failed"]
    w, cmd = out.result.trace.array("base_twist")[:, 3:], out.result.trace.array("command")
    raw, corrected, tighter = [], [], 0
    for k in range(2, len(steps)):
        s, prev = steps[k], steps[k - 1]
        assert np.array_equal(s["command"], cmd[k - 1])  # the servo model knows the command the plant got
        (w0, W), angle = s["before"]
        rate = w[k] - (w0[0] + W[0] @ cmd[k - 1])  # the plant's base rate less the rows' prediction
        assert np.abs(s["bias"][0][0] - rate).max() <= EQ4_TOL, (k, s["bias"][0][0], rate)
        if angle is not None:
            assert abs(s["bias"][1][0]) <= ANGLE_ONE_PERIOD_TOL, (k, s["bias"][1])
        raw.append(rate)
        corrected.append(rate - prev["bias"][0][0])
        assert np.all(s["u"] <= s["u0"]) and np.all(s["l"] >= s["l0"]), k
        tighter += int(np.any(s["u"] < s["u0"]) or np.any(s["l"] > s["l0"]))
    assert tighter > len(steps) // 2, tighter
    rms = lambda e: float(np.sqrt(np.mean(np.square(e))))  # noqa: E731
    # measured on these 1.5 s: 4.0e-5 rad/s rms, 3.0e-6 corrected (0.076x); over the full run 1.8e-4 and
    # 1.6e-5 (0.09x; the bias's lag-1 autocorrelation 0.996)
    assert rms(corrected) <= 0.25 * rms(raw), (rms(corrected), rms(raw))
    assert len(steps[-1]["bias"][0]) == len(RATE_PATH) and len(steps[-1]["bias"][1]) == len(ANGLE_PATH)


@pytest.mark.slow
def test_closed_loop_keeps_the_base(run_cached):
    """circle_base_attitude on the MuJoCo plant: the base turns at most the 0.1 rad bound, and once the
    start's rates (set before the controller acts) have settled, no component of the plant's base rate
    leaves its 0.05 rad/s bound, though its joints follow the commands through the servos, which lag and
    overshoot (RATE_OVERSHOOT); the commanded joint rates keep each component within the bound in the
    controller's model too; every command moves the end effectors as one rigid target at the measured
    grasp (every step is relaxed here); 0 fallback steps, the run PASSes; the unbounded circle turns the
    base more than twice as far."""
    out = run_cached("circle_base_attitude")
    s = out.summary
    assert s["verdict"] == "PASS", s["failed"]
    assert_default_solver_solved_every_step(s)
    tr = out.result.trace
    rot = tr.array("base_rotation")
    w = tr.array("base_twist")[:, 3:]
    # measured 0.099985 rad (main before the offset-free rows: 0.10022, the closed chain's slow modes
    # carrying the angle past its heading; 0.10037 before the heading row took the servos' coast)
    assert rot.max() <= 0.1, rot.max()
    # measured 0.99849x (main before: 1.0084x, the servo model's one-period error 2e-4 rad/s rms)
    assert np.abs(w[SETTLE:]).max() <= 0.05, np.abs(w[SETTLE:]).max() / 0.05
    assert np.abs(tr.array("thetadot")[SETTLE:]).max() / 0.5 <= RATE_OVERSHOOT
    # the commands: the controller's model of the base rate (Eq. 4) at the commanded joint rates,
    # at every 7th recorded state
    ev, cmd = out.sim.task.eval, tr.array("command")
    pos, quat, theta = tr.array("base_pos"), tr.array("base_quat"), tr.array("theta")
    worst = nonrigid = 0.0
    for k in range(0, len(cmd) - 1, 7):  # the last row commands nothing
        st = ev.state(pos[k], quat_to_mat(quat[k]), theta[k])
        Hb, Hm = ev.momentum_matrices(st)
        worst = max(worst, float(np.abs(np.linalg.solve(Hb, Hm)[3:] @ cmd[k]).max()))
        GT = ev.grasp_transpose(st.target_R)  # at the measured target attitude
        v = st.J @ cmd[k]
        nonrigid = max(nonrigid, float(np.abs(v - GT @ np.linalg.lstsq(GT, v, rcond=None)[0]).max()))
    assert worst <= 0.05 * (1 + 1e-9), worst
    assert nonrigid <= NONRIGID_TOL, nonrigid  # one rigid target: the commands do not fight the welds
    free = run_cached("circle").summary["base_attitude"]["rotation_max_rad"]
    assert free > 2 * 0.1, free  # measured 0.323 rad (0.357 before the relaxed problem of issue 14)
