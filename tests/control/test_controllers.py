"""The three controllers (compositions of pieces) on real task terms, with the real solvers
(OSQP, DAQP), no mocks.

States: the minimum-norm grasp of the circle's start (a closed chain, base at the origin),
asked for the circle's initial target twist; a handful of nearby states along the minimum-
norm motion; and the same state with a tiny rate limit, where Eq. 22 has no solution.
"""

from __future__ import annotations

import numpy as np
import pytest

from mjspace.control import (
    ClosedFormController,
    DaqpSolver,
    OsqpSolver,
    QPController,
    TaskModel,
    make_controller,
    make_pieces,
)
from mjspace.control.pieces.closed_chain import INTERNAL_RATIO, SLACK_QUAD, internal_basis
from mjspace.control.qp import RELAX_TOL
from mjspace.errors import ConfigError
from mjspace.scenario.settings import ControllerSettings

EQ_TOL = 1e-6  # |J thetadot - rhs| at feasible states; measured 1e-15 (DAQP), 1e-8 (OSQP, eps 1e-7)
SLACK_TOL = 1e-9  # target-twist slack at feasible states; measured < 1e-20 (DAQP), 1e-16 (OSQP, polished)
AGREE_TOL = 1e-9  # |thetadot_osqp - thetadot_daqp| at slack weight 10; measured 3e-13 (4e-10 at 100, 3e-7 at 1e3)
OSQP_RHO = 10.0  # a slack weight OSQP converges at: its eps_rel is relative to |q|, and the default
# weights (1e6 target, 1e8 internal) make that tolerance meaningless (see test_osqp_at_default_weights)

TARGET = np.array([2.0, 0.0, 0.0])  # the circle's start [m]
TWIST = np.array([0.0, 0.3 * np.pi / 5, 0.0, 0.0, 0.0, 0.0])  # its initial target twist [m/s, rad/s]


def _task(chain, **kw):
    return TaskModel(chain, ControllerSettings(index="ms", **kw))


def _terms(task, theta, twist=TWIST, need_gradient=True):
    return task.terms(np.zeros(3), np.eye(3), theta, TARGET, np.eye(3), twist, need_gradient)


def _path(task, theta0, k=6, dt=0.01):
    """Nearby states: follow the minimum-norm rates for k control periods (kinematically)."""
    out, th = [], theta0.copy()
    for _ in range(k):
        t = _terms(task, th)
        out.append(t)
        th = th + dt * (task.pinv(t) @ t.rhs)
    return out


def _qp(task, t):
    """The QP the default composition (the paper's Eq. 22) builds for terms t, from a fresh controller."""
    return make_controller(task).problem(t)


def test_qp_composition_is_eq_22_with_its_slacks(chain, theta0):
    task = _task(chain)
    t = _terms(task, theta0)
    s = task.settings
    ctrl = make_controller(task)
    assert [p.name for p in ctrl.pieces] == ["closed_chain", "manipulability", "rate_limit", "regularisation"]
    qp = ctrl.problem(t)
    n, nv = chain.n, chain.n + 12 + 12  # thetadot, s+, s-, n+, n-
    assert qp.nv == nv and qp.n == n
    assert qp.A_eq.shape == (12, nv) and qp.b_eq.shape == (12,) and qp.q.shape == (nv,)
    np.testing.assert_array_equal(qp.P_diag, np.r_[task.w_diag, np.full(24, SLACK_QUAD)])
    rho = s.slack_weight
    np.testing.assert_array_equal(qp.q, np.r_[-s.alpha * t.grad, np.full(12, rho), np.full(12, INTERNAL_RATIO * rho)])
    np.testing.assert_array_equal(qp.A_eq[:, :n], t.J)
    np.testing.assert_array_equal(qp.A_eq[:, n : n + 6], -t.G.T)
    np.testing.assert_array_equal(qp.A_eq[:, n + 6 : n + 12], t.G.T)
    Un = qp.A_eq[:, n + 18 :]
    np.testing.assert_array_equal(qp.A_eq[:, n + 12 : n + 18], -Un)
    assert np.abs(Un.T @ Un - np.eye(6)).max() <= 1e-14 and np.abs(t.G @ Un).max() <= 1e-14
    np.testing.assert_array_equal(qp.b_eq, t.rhs)
    np.testing.assert_array_equal(qp.lb, np.r_[-task.rate_limit, np.zeros(24)])
    np.testing.assert_array_equal(qp.ub, np.r_[task.rate_limit, np.full(24, np.inf)])
    assert qp.A_in.shape == (0, nv)
    # the controller's cached columns make the very same problem as a fresh one, step after step
    for tk in _path(task, theta0, 3):
        a, b = ctrl.problem(tk), _qp(task, tk)
        for f in ("P_diag", "q", "A_eq", "b_eq", "lb", "ub"):
            np.testing.assert_array_equal(getattr(a, f), getattr(b, f))


def test_free_rotation_drops_the_angular_slack_penalty(chain, theta0):
    task = TaskModel(chain, ControllerSettings(index="ms"), pose="position")
    t = _terms(task, theta0)
    qp = _qp(task, t)
    n = chain.n
    assert np.all(qp.q[n : n + 3] == 1e6) and np.all(qp.q[n + 3 : n + 6] == 0.0)
    cmd = make_controller(task)(t)
    assert np.all(cmd.slack[3:] == 0.0)


@pytest.mark.parametrize("solver", ["osqp", "daqp"])
def test_feasible_steps_hold_the_equality_with_zero_slack(chain, theta0, solver):
    task = _task(chain, solver=solver, **({"slack_weight": OSQP_RHO} if solver == "osqp" else {}))
    ctrl = make_controller(task)
    for t in _path(task, theta0):
        cmd = ctrl(t)
        assert cmd.status == "solved" and not cmd.relaxed
        assert np.linalg.norm(t.J @ cmd.thetadot - t.rhs) <= EQ_TOL
        assert np.abs(cmd.slack).max() <= SLACK_TOL
        assert np.all(np.abs(cmd.thetadot) <= task.rate_limit)
        assert cmd.equality_miss <= RELAX_TOL


def test_osqp_and_daqp_agree(chain, theta0):
    """Same QP, two solvers, each warm-started along the path (at a weight OSQP can converge at)."""
    terms = _path(_task(chain), theta0)
    a = make_controller(_task(chain, solver="osqp", slack_weight=OSQP_RHO))
    b = make_controller(_task(chain, solver="daqp", slack_weight=OSQP_RHO))
    for t in terms:
        ca, cb = a(t), b(t)
        assert ca.status == cb.status == "solved"
        assert np.abs(ca.thetadot - cb.thetadot).max() <= AGREE_TOL


def test_daqp_warm_start_equals_a_cold_solve(chain, theta0):
    task = _task(chain, solver="daqp")
    warm = make_controller(task)
    for t in _path(task, theta0):
        assert np.abs(warm(t).thetadot - make_controller(task)(t).thetadot).max() <= 1e-12  # measured 1e-16


def test_osqp_at_default_weights_is_never_better_than_daqp(chain, theta0):
    """At the default weights OSQP runs out of iterations (the scaled-pinv fallback) or stops
    at a feasible but suboptimal point (measured: cost 0.072 against DAQP's -0.0088); the
    strictly convex QP has one optimum, and DAQP's cost is never above OSQP's."""
    task = _task(chain)
    s = task.settings
    o, d = OsqpSolver(s.eps), DaqpSolver()
    for t in _path(task, theta0, 3):
        qp = _qp(task, t)
        xd, _, _ = d.solve(qp)
        xo, _, _ = o.solve(qp)
        cost = lambda x: 0.5 * x @ (qp.P_diag * x) + qp.q @ x  # noqa: E731
        assert np.abs(qp.A_eq @ xd - qp.b_eq).max() <= 1e-12 and np.all(xd >= qp.lb - 1e-12)
        assert np.all(xd <= qp.ub + 1e-12)
        if xo is not None:
            assert cost(xd) <= cost(xo) + 1e-9


@pytest.mark.parametrize("solver", ["osqp", "daqp"])
def test_infeasible_rate_limit_relaxes_and_reports_the_slack(chain, theta0, solver):
    """0.01 rad/s cannot move the target at 0.19 m/s: the target-twist slack takes the rest."""
    task = _task(chain, solver=solver, rate_limit=0.01)
    ctrl = make_controller(task)
    for t in _path(_task(chain), theta0, 3):
        cmd = ctrl(t)  # the same terms, judged against this task's limit
        assert np.all(np.abs(cmd.thetadot) <= task.rate_limit + 1e-15)
        assert cmd.relaxed
        if solver == "daqp":  # exact: always the relaxed QP solution
            assert cmd.status == "relaxed"
        else:  # OSQP may run out of iterations on this badly scaled QP: then the scaled pinv fallback
            assert cmd.status in ("relaxed", "fallback")
        if cmd.status == "relaxed":
            assert np.linalg.norm(cmd.slack) > 1e-3  # most of the 0.19 m/s
            # what is not slack is met: J thetadot = rhs + G^T s (+ the internal slack)
            assert np.linalg.norm(t.J @ cmd.thetadot - t.rhs - t.G.T @ cmd.slack) <= 1e-5


@pytest.mark.parametrize("limit", [0.5, 0.3])
def test_qp_commands_stay_within_the_scenario_rate_limit(chain, theta0, limit):
    """A task ten times too fast for the limit: the QP saturates at the limit the scenario gave
    (compared with the number itself, not with the task's copy of it) and never beyond."""
    task = _task(chain, rate_limit=limit)
    cmd = make_controller(task)(_terms(task, theta0, twist=10 * TWIST))
    assert cmd.relaxed
    assert np.abs(cmd.thetadot).max() <= limit * (1 + 1e-12)
    assert np.abs(cmd.thetadot).max() >= limit * (1 - 1e-9)  # bang-bang: the bound is active


def test_pseudoinverse_meets_the_equality(chain, theta0):
    task = _task(chain, method="pi")
    ctrl = make_controller(task)
    assert isinstance(ctrl, ClosedFormController) and [p.name for p in ctrl.pieces] == ["closed_chain"]
    for t in _path(task, theta0, 3):
        cmd = ctrl(t)
        assert np.linalg.norm(t.J @ cmd.thetadot - t.rhs) <= 1e-12 * max(1.0, np.linalg.norm(t.rhs))
        assert cmd.equality_miss <= 1e-12


def test_gradient_projection_null_space_term_does_not_change_J_thetadot(chain, theta0):
    task = _task(chain, method="gp", gp_gain=5.0)
    gp, pi = make_controller(task), make_controller(_task(chain, method="pi", gp_gain=5.0))
    assert [p.name for p in gp.pieces] == ["closed_chain", "null_space_gradient"]
    for t in _path(task, theta0, 3):
        a, b = gp(t), pi(t)
        d = a.thetadot - b.thetadot
        assert np.linalg.norm(d) > 1e-6  # the term is there ...
        assert np.linalg.norm(t.J @ d) <= 1e-12  # ... and invisible to the task


def test_damped_pinv_near_a_singularity(chain, theta0):
    """Below the threshold J J^T is damped: the pseudoinverse stays finite and equals the SVD formula."""
    task = _task(chain, damping_threshold=10.0)  # every state counts as near-singular
    t = _terms(task, theta0)
    assert t.damping > 0
    U, S, Vt = np.linalg.svd(t.J, full_matrices=False)
    expect = (Vt.T * (S / (S**2 + t.damping))) @ U.T
    assert np.abs(task.pinv(t) - expect).max() <= 1e-12


def test_unknown_controller_and_solver_are_config_errors(chain):
    with pytest.raises(ConfigError):
        make_controller(_task(chain, method="nope"))
    with pytest.raises(ConfigError):
        make_controller(_task(chain, solver="nope"))
    assert internal_basis(np.eye(6, 12)).shape == (12, 6)


@pytest.mark.parametrize("method, pieces, needle", [
    ("qp", ("closed_chain", "nope"), "unknown piece 'nope'"),
    ("qp", ("closed_chain", "rate_limit"), "regularisation"),  # no cost on the joint rates: singular
    ("qp", ("manipulability", "regularisation"), "task piece"),
    ("pi", ("closed_chain", "rate_limit"), "no closed form"),
    ("gp", ("null_space_gradient",), "no task piece"),
])
def test_compositions_that_cannot_work_are_config_errors(chain, method, pieces, needle):
    with pytest.raises(ConfigError, match=needle) as e:
        make_controller(_task(chain, method=method, pieces=pieces))
    assert e.value.field == "controller.pieces"


def test_pieces_list_replaces_the_methods_own(chain, theta0):
    """The qp composition without the manipulability objective is the QP with alpha = 0."""
    t = _terms(_task(chain), theta0)
    a = make_controller(_task(chain, pieces=("closed_chain", "rate_limit", "regularisation")))
    b = make_controller(_task(chain, alpha=0.0))
    assert not a.needs_gradient and b.needs_gradient
    qa, qb = a.problem(t), b.problem(t)
    np.testing.assert_array_equal(qa.A_eq, qb.A_eq)
    assert np.all(qa.q == qb.q)  # -0.0 * grad == 0.0
    np.testing.assert_array_equal(a(t).thetadot, b(t).thetadot)


def test_make_pieces_builds_them_in_order(chain):
    names = ["regularisation", "closed_chain"]
    assert [p.name for p in make_pieces(_task(chain), names)] == names


def test_a_state_dependent_bound_updates_the_daqp_workspace_in_place(chain, theta0):
    """A limit that changes every step (here: the rate limit scaled per step) must not rebuild
    DAQP's workspace; the warm-started in-place solve equals a cold one."""
    task = _task(chain, solver="daqp")
    ctrl = make_controller(task)
    assert isinstance(ctrl, QPController)
    base = task.rate_limit.copy()
    models = set()
    for k, t in enumerate(_path(task, theta0, 4)):
        task.rate_limit[:] = base * (1.0 + 0.1 * k)
        warm = ctrl(t)
        models.add(id(ctrl.backend.model))
        cold = make_controller(task)(t)
        assert np.abs(warm.thetadot - cold.thetadot).max() <= 1e-12
        assert np.all(np.abs(warm.thetadot) <= task.rate_limit + 1e-15)
    task.rate_limit[:] = base
    assert len(models) == 1
