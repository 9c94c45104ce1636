"""The QP controller (Eq. 22 exactly where feasible, else the nearest achievable target twist) with
the real solvers, OSQP and DAQP, on real task terms and in the closed loop on the real plant.

States: tests/control/controller_states.py, under generous, tight and tiny rate limits (where
Eq. 22 has no solution).
"""

from __future__ import annotations

import copy
import dataclasses

import numpy as np
import pytest

from controller_states import TARGET, TWIST, make_task, path
from mjspace.control import QPProblem, farkas_margin, make_controller
from mjspace.control.pieces.base import Layout
from mjspace.control.pieces.base_attitude import base_rate_rows
from mjspace.control.pieces.closed_chain import MISS, ClosedChainRows
from mjspace.control.qp import EQ22, RELAXED
from mjspace.model.feasibility import min_max_rate
from mjspace.model.grasp import desired_ee_poses, ee_pose_error, grasp_matrix, grasp_points
from mjspace.model.lie import so3_exp
from mjspace.scenario.toml_io import load_scenario, with_overrides
from mjspace.sim.factory import build_simulation

# |thetadot - direct solve of Eq. 22| on feasible states. OSQP polishes its ADMM point on the
# active set (measured 1e-15 here); an unpolished ADMM point at eps 1e-5 would be ~1e-5 off.
DIRECT_TOL = 1e-9
ACTIVE_TOL = 1e-9  # |thetadot_i| within this of the limit counts as on it [rad/s]
# OSQP vs DAQP commands on the same states, per step [rad/s]. Measured along the full-length
# closed loops (DAQP solving the terms OSQP's loop sees): circle 2.0e-11, sine 6.3e-11, circle at
# alpha = 0 1.3e-11 (every step polished: the two solve the same KKT system); 1e-8 leaves room for
# the round-off of that system (1/sigma_min(J) ~ 170) and is 2e-8 of the 0.5 rad/s limit.
AGREE_TOL = 1e-8
INTERNAL_TOL = 1e-8  # |U_n^T (J thetadot - rhs)| on relaxed steps [m/s]: polished, measured < 1e-12


def _direct_eq22(task, t, thetadot):
    """Eq. 22 solved directly on the active set read off `thetadot`, in the original rows J thetadot = rhs
    (or, position-only, with the target's angular velocity w as free unknowns: J thetadot - G_w^T w = rhs):

        [W  J^T  E^T] [thetadot]   [alpha grad]
        [J   0    0 ] [   y    ] = [   rhs    ]
        [E   0    0 ] [   nu   ]   [ +-limit  ]

    Returns (thetadot, nu * sign(thetadot_A)); optimality needs the second >= 0 (each multiplier pushes
    against its bound)."""
    s = task.settings
    J, lim = t.J, task.rate_limit
    n = J.shape[1]
    if t.free_rotation:
        J = np.hstack([J, -t.G[3:].T])
    nv = J.shape[1]
    act = np.where(np.abs(np.abs(thetadot) - lim) <= ACTIVE_TOL)[0]
    E = np.zeros((act.size, nv))
    E[np.arange(act.size), act] = 1.0
    W = np.zeros((nv, nv))
    W[:n, :n] = np.diag(task.w_diag)
    me = J.shape[0]
    K = np.block([[W, J.T, E.T], [J, np.zeros((me, me + act.size))], [E, np.zeros((act.size, me + act.size))]])
    rhs = np.concatenate([np.r_[s.alpha * t.grad, np.zeros(nv - n)], t.rhs, np.sign(thetadot[act]) * lim[act]])
    sol = np.linalg.solve(K, rhs)  # nonsingular: w is fixed by J thetadot, the rows are independent
    return sol[:n], sol[nv + me :] * np.sign(thetadot[act])


def test_the_rows_are_the_closed_chain_equality(chain, theta0):
    """M thetadot = c is J thetadot = rhs in other rows: T is invertible, and its internal rows see no target twist.
    Eq. 22 takes them at the goal attitude, the relaxed problem at the measured one, with the miss block (s, then
    the variable held at 1 that carries delta): with that block at zero its constraints are Eq. 22's."""
    task = make_task(chain)
    t = path(task, theta0, 1)[0]
    ctrl = make_controller(task)
    rows, meas = ctrl.task_piece.closed_chain_rows(t), ctrl.task_piece.measured_rows(t)
    assert rows.G is t.G and meas.G is t.G_meas
    for r in (rows, meas):
        assert r.T.shape == (12, 12) and np.linalg.cond(r.T) < 1e3
        assert np.abs(r.U_n.T @ r.G.T).max() <= 1e-14 and np.abs(r.U_n.T @ r.U_n - np.eye(6)).max() <= 1e-14
        assert np.abs(r.G_left @ r.G.T - np.eye(6)).max() <= 1e-12  # target rows read the target twist back
    eq22, relaxed = ctrl.problem(t), ctrl.relaxed_problem(t)
    n = chain.n
    assert eq22.nv == n and eq22.A_in.shape == (0, n)
    np.testing.assert_allclose(eq22.A_eq, rows.T @ t.J, rtol=0, atol=1e-15)
    np.testing.assert_allclose(eq22.b_eq, rows.T @ t.rhs, rtol=0, atol=1e-15)
    np.testing.assert_array_equal(eq22.P_diag, task.w_diag)
    np.testing.assert_array_equal(eq22.q, -task.settings.alpha * t.grad)
    np.testing.assert_array_equal(eq22.ub, task.rate_limit)
    np.testing.assert_array_equal(relaxed.A_eq[:, :n], meas.T @ t.J)
    np.testing.assert_array_equal(relaxed.b_eq, meas.T @ t.rhs)
    # the same equality: T_meas^-1 takes the relaxed rows back to J thetadot = rhs
    Ti = np.linalg.inv(meas.T)
    np.testing.assert_allclose(Ti @ relaxed.A_eq[:, :n], t.J, rtol=0, atol=1e-12)
    np.testing.assert_allclose(Ti @ relaxed.b_eq, t.rhs, rtol=0, atol=1e-12)
    miss = relaxed.layout.var[MISS]
    assert miss == slice(n, n + 7)
    np.testing.assert_array_equal(relaxed.A_eq[:6, n : n + 6], -np.eye(6))
    np.testing.assert_array_equal(relaxed.A_eq[6:, n : n + 6], 0.0)
    np.testing.assert_array_equal(relaxed.A_eq[:6, n + 6], 0.0)
    mu = task.settings.relax_damping
    np.testing.assert_array_equal(relaxed.P_diag, np.r_[mu * task.w_diag, np.ones(7)])
    assert np.all(relaxed.q == 0) and np.all(relaxed.ub[:n] == task.rate_limit)
    assert np.all(np.isinf(relaxed.lb[n : n + 6])) and relaxed.lb[n + 6] == relaxed.ub[n + 6] == 1.0
    free = ClosedChainRows(t.G, free_rotation=True)
    assert free.T.shape == (9, 12)  # the target's rotation is not asked for
    pos_task = make_task(chain, pose="position")
    pos, tp = make_controller(pos_task), path(pos_task, theta0, 1)[0]
    assert tp.G_meas is tp.G  # the goal attitude is the measured one
    pq, rq = pos.problem(tp), pos.relaxed_problem(tp)
    assert pq.A_eq.shape == (9, n) and rq.layout.var[MISS] == slice(n, n + 3)  # no delta column
    np.testing.assert_array_equal(rq.A_eq[:, :n], pq.A_eq)
    np.testing.assert_array_equal(rq.b_eq, pq.b_eq)


def _tight_limit(task, t) -> float:
    """2 % above the smallest rate limit that meets the equality at `t` (the feasibility LP): feasible, rates on their bounds."""
    J, rhs = t.J, t.rhs
    if t.free_rotation:
        P = task.free_rotation_projector(t)
        J, rhs = P @ J, P @ rhs
    return 1.02 * min_max_rate(J, rhs)


@pytest.mark.parametrize("solver", ["osqp", "daqp"])
@pytest.mark.parametrize("pose", ["full", "position"])
def test_feasible_states_equal_a_direct_solve_of_eq22(chain, theta0, solver, pose):
    """Where the limits allow the equality the command is Eq. 22's optimum, without slack: at 5 rad/s
    (no rate on a bound), warm-started along the path, and at each state's tight limit (several on a bound)."""
    states = path(make_task(chain, pose=pose), theta0)
    wide = make_controller(make_task(chain, pose=pose, solver=solver, rate_limit=5.0))
    on_bounds = 0
    for t in states:
        tight = make_task(chain, pose=pose, solver=solver, rate_limit=_tight_limit(make_task(chain, pose=pose), t))
        for task, ctrl in ((wide.task, wide), (tight, make_controller(tight))):
            cmd = ctrl(t)
            assert cmd.status == "solved" and not cmd.relaxed and cmd.solves == 1
            direct, push = _direct_eq22(task, t, cmd.thetadot)
            assert np.abs(cmd.thetadot - direct).max() <= DIRECT_TOL
            assert np.all(push >= -1e-9)  # the KKT point is the optimum
            assert np.all(np.abs(cmd.thetadot) <= task.rate_limit)
            assert cmd.equality_miss <= 1e-7
            on_bounds += push.size
            if task is wide.task:
                assert push.size == 0
    assert on_bounds >= len(states)  # states with rates on their bounds were among them


@pytest.mark.parametrize("solver", ["osqp", "daqp"])
def test_infeasible_states_relax_with_a_proof(chain, theta0, solver):
    """0.01 rad/s cannot move the target at 0.19 m/s: the relaxed problem's multipliers prove Eq. 22
    infeasible, the target's twist falls short, the internal motion is still exact."""
    task = make_task(chain, solver=solver, rate_limit=0.01)
    ctrl = make_controller(task)
    for i, t in enumerate(path(make_task(chain), theta0, 4)):  # the same terms, judged against this task's limit
        cmd = ctrl(t)
        assert cmd.status == "relaxed" and cmd.relaxed and cmd.capped == cmd.failed == 0
        # the first step tries Eq. 22 (the solver says infeasible), the next ones prove it from the relaxed solve
        assert [name for name, _ in ctrl.last_solves] == ([EQ22, RELAXED] if i == 0 else [RELAXED])
        assert dict(ctrl.last_solves).get(EQ22, None) is None or dict(ctrl.last_solves)[EQ22].status == "infeasible"
        sol = dict(ctrl.last_solves)[RELAXED]
        rqp = ctrl.relaxed_problem(t)
        assert farkas_margin(rqp, sol.y_eq, sol.y_in, drop=rqp.layout.var[MISS]) > 0
        assert np.all(np.abs(cmd.thetadot) <= task.rate_limit)
        U = ctrl.task_piece.measured_rows(t).U_n
        res = t.J @ cmd.thetadot - t.rhs
        closure = task.gain * task.closure_error(t)
        assert np.abs(U.T @ (t.J @ cmd.thetadot - closure)).max() <= INTERNAL_TOL  # one rigid target
        assert np.linalg.norm(cmd.slack) > 1e-3  # the target twist falls short (the state needs 0.01-0.47 rad/s)
        internal = U @ (U.T @ (t.rhs - closure))  # what Eq. 22 asks beyond the closure feedback: not asked
        np.testing.assert_allclose(res, t.G_meas.T @ cmd.slack - internal, rtol=0, atol=INTERNAL_TOL)
        assert cmd.calls.startswith(EQ22 if i == 0 else RELAXED)


# A state whose target lags its goal attitude by 0.15 rad (as on circle_base_attitude's relaxed steps, up to
# 0.05 rad, and circle_clearance's with the full pose, 0.19 rad), with a goal angular velocity, so that Eq. 22's
# rhs holds both parts of delta (the chords of the pose error, the goal attitude's feed-forward).
LAG_ROTATION = np.array([0.05, -0.1, 0.1])  # [rad], |.| = 0.15
LAG_TWIST = np.r_[TWIST[:3], 0.0, 0.0, 0.05]  # [m/s, rad/s]


def _lagging(task, theta):
    return task.terms(np.zeros(3), np.eye(3), theta, TARGET, so3_exp(LAG_ROTATION), LAG_TWIST, need_gradient=True)


def test_relaxed_commands_are_rigid_at_the_measured_grasp(chain, theta0):
    """Where the target lags its goal attitude, the relaxed command's end-effector twist is one rigid target's at
    the measured grasp (plus the closure feedback, ~0 here), though Eq. 22's rhs asks an internal motion there:
    delta against its definition built from model/grasp.py, independently of the evaluator's rows. (With the
    rows at the goal attitude the relaxed problem kept that ask, and at this limit it was infeasible: fallback.)"""
    task = make_task(chain, rate_limit=0.01)
    t = _lagging(task, theta0)
    st = t.state
    G = grasp_matrix(grasp_points(st.target_R[None], chain.grasp))[0]  # at the measured target attitude
    np.testing.assert_allclose(t.G_meas, G, rtol=0, atol=1e-15)
    rigid = G.T @ np.linalg.solve(G @ G.T, G)  # projector onto range(G^T): the welded grasp's twists
    p_des, R_des = desired_ee_poses(st.target_p, st.target_R, chain.grasp)
    closure = task.gain * ee_pose_error(p_des, R_des, st.ee_p, st.ee_R).ravel()
    assert np.abs(closure).max() <= 1e-12  # the IK grasp is closed: e_c is round-off
    asked = (np.eye(12) - rigid) @ t.rhs  # Eq. 22's internal ask (the goal-attitude rows' relaxed steps kept it)
    assert np.linalg.norm(asked) > 1e-2, np.linalg.norm(asked)  # measured 0.19 m/s, rad/s
    ctrl = make_controller(task)
    cmd = ctrl(t)
    assert cmd.status == "relaxed" and cmd.capped == cmd.failed == 0
    assert min_max_rate(t.J, t.rhs) > task.rate_limit[0]  # Eq. 22 is infeasible indeed (the feasibility LP)
    U = ctrl.task_piece.measured_rows(t).U_n
    np.testing.assert_allclose(ctrl.relaxed_problem(t).A_eq[6:, -1], U.T @ (t.rhs - closure), rtol=0, atol=1e-12)
    v = t.J @ cmd.thetadot
    assert np.abs((np.eye(12) - rigid) @ (v - closure)).max() <= INTERNAL_TOL, np.abs(v - rigid @ v).max()


def test_delta_fakes_no_proof_of_infeasibility(chain, theta0):
    """At 2 % above the smallest rate limit that meets Eq. 22 at a lagging state, after a relaxed step (so the
    relaxed problem is solved first): its certificate, taken with the miss block (delta's variable too) at zero,
    must fail, and Eq. 22 is solved."""
    probe = make_task(chain)
    t = _lagging(probe, theta0)
    limit = 1.02 * min_max_rate(t.J, t.rhs)
    task = make_task(chain, rate_limit=limit)
    ctrl = make_controller(task)
    far = _lagging(task, theta0)
    far.rhs = 10.0 * far.rhs  # ten times the motion: infeasible at this limit
    assert ctrl(far).status == "relaxed"
    cmd = ctrl(_lagging(task, theta0))
    assert [name for name, _ in ctrl.last_solves] == [RELAXED, EQ22]
    assert cmd.status == "solved" and cmd.equality_miss <= 1e-7


def _box_problem(A: np.ndarray, b: np.ndarray, lim: np.ndarray, A_in=None, l_in=None, u_in=None) -> QPProblem:
    mi = 0 if A_in is None else A_in.shape[0]
    qp = QPProblem(Layout(n=A.shape[1], var={"thetadot": slice(0, A.shape[1])}, eq={}, ineq={}, nv=A.shape[1],
                          n_eq=A.shape[0], n_in=mi))
    qp.A_eq[:], qp.b_eq[:], qp.lb[:], qp.ub[:] = A, b, -lim, lim
    if mi:
        qp.A_in[:], qp.l_in[:], qp.u_in[:] = A_in, l_in, u_in
    return qp


def test_farkas_margin_is_never_positive_for_a_feasible_system():
    rng = np.random.default_rng(0)
    M = rng.normal(size=(5, 8))
    x = rng.uniform(-1, 1, size=8)
    lim = np.ones(8)
    C = rng.normal(size=(3, 8))
    qp = _box_problem(M, M @ x, lim, C, C @ x - rng.uniform(0, 1, 3), C @ x + rng.uniform(0, 1, 3))
    for _ in range(200):
        assert farkas_margin(qp, rng.normal(size=5), rng.normal(size=3)) <= 1e-12
    # x1 = 2 with |x1| <= 1: e_1 proves it, by 1
    assert farkas_margin(_box_problem(np.eye(5, 8), 2.0 * np.eye(5)[0], lim), np.eye(5)[0], np.zeros(0)) == pytest.approx(1.0)
    # x1 = 0.5 is feasible in the box, but not with the row 0.8 <= x1 <= 0.9: (y, z) = (1, -1) proves it, by 0.3
    qp = _box_problem(np.eye(1, 8), np.array([0.5]), lim, np.eye(1, 8), np.array([0.8]), np.array([0.9]))
    assert farkas_margin(qp, np.array([1.0]), np.array([-1.0])) == pytest.approx(0.3)


def _shadowed(name: str, duration: float | None):
    """The packaged scenario with OSQP (its default), and DAQP solving the same terms on every step beside it."""
    sc = load_scenario(name)
    if duration is not None:
        sc = with_overrides(sc, **{"trajectory.duration": duration})
    assert sc.controller.solver == "osqp"  # the default
    sim = build_simulation(sc)
    osqp_ctrl = sim.controller
    daqp_task = copy.copy(sim.task)  # the same model, another solver setting
    daqp_task.settings = dataclasses.replace(sim.task.settings, solver="daqp")
    daqp_ctrl = make_controller(daqp_task)
    rows = []

    def both(terms):
        a, b = osqp_ctrl(terms), daqp_ctrl(terms)
        rows.append((a.status, b.status, float(np.abs(a.thetadot - b.thetadot).max()), a.capped + a.failed,
                     b.capped + b.failed))
        return a

    both.needs_gradient = True  # type: ignore[attr-defined]
    sim.controller = both
    return sim.run(), rows


def _check_agreement(res, rows):
    assert res.ended == "completed"
    sa, sb, dx, bad_a, bad_b = zip(*rows)
    assert sa == sb  # same verdict (solved / relaxed) on every step
    assert "fallback" not in sa and sum(bad_a) == sum(bad_b) == 0
    assert max(dx) <= AGREE_TOL
    return sa


def test_osqp_and_daqp_agree_on_a_short_closed_loop():
    res, rows = _shadowed("circle", 1.5)
    sa = _check_agreement(res, rows)
    assert "solved" in sa and "relaxed" in sa  # both kinds of step were compared


@pytest.mark.slow
@pytest.mark.parametrize("name", ["circle", "sine"])
def test_osqp_and_daqp_agree_on_every_step_at_full_length(name):
    res, rows = _shadowed(name, None)
    _check_agreement(res, rows)


def test_a_constraint_piece_with_its_own_variables_serves_both_problems(chain, theta0):
    """base_attitude (inequality rows, and with a weight auxiliary variables and equality rows) is the
    same object in Eq. 22 and in the relaxed problem, whose layouts differ by the miss s: each problem
    gets the piece's rows in its own slices, and relaxing to a tiny rate limit still proves Eq. 22
    infeasible with those rows in the certificate."""
    pieces = ("closed_chain", "manipulability", "rate_limit", "regularisation", "base_attitude")
    task = make_task(chain, pieces=pieces, base_attitude_weight=10.0, base_rate_limit=0.05, rate_limit=0.01)
    ctrl = make_controller(task)
    t = path(task, theta0, 1)[0]  # its own terms: the piece reads the state they were taken at
    n = chain.n
    for qp in (ctrl.problem(t), ctrl.relaxed_problem(t)):
        eq, om, ineq = qp.layout.eq["base_attitude"], qp.layout.var["omega_b"], qp.layout.ineq["base_attitude"]
        np.testing.assert_array_equal(qp.A_eq[eq, om], -np.eye(3))
        np.testing.assert_array_equal(qp.A_eq[eq, :n], qp.A_in[ineq][:3, :n])  # A_w in both
        assert np.all(qp.u_in[ineq][:3] == 0.05)
    eq22, relaxed = ctrl.problem(t), ctrl.relaxed_problem(t)
    np.testing.assert_array_equal(relaxed.A_in[:, :n], eq22.A_in[:, :n])
    for _ in range(2):
        cmd = ctrl(t)
        assert cmd.status == "relaxed" and cmd.capped == cmd.failed == 0
        assert np.all(np.abs(base_rate_rows(t) @ cmd.thetadot) <= 0.05 + 1e-9)
