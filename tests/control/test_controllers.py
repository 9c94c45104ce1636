"""The three controllers (compositions of pieces) on real task terms, with the real solvers
(OSQP, DAQP), no mocks.

States: the minimum-norm grasp of the circle's start (a closed chain, base at the origin),
asked for the circle's initial target twist; a handful of nearby states along the minimum-
norm motion; and the same state with a tiny rate limit, where Eq. 22 has no solution.
"""

from __future__ import annotations

import numpy as np
import pytest

from controller_states import TWIST, make_task, path, start_terms
from mjspace.control import (
    ClosedFormController,
    QPController,
    make_controller,
    make_pieces,
)
from mjspace.control.pieces.closed_chain import internal_basis
from mjspace.errors import ConfigError

EQ_TOL = 1e-6  # |J thetadot - rhs| at feasible states; measured 1e-15 (DAQP and polished OSQP)
SLACK_TOL = 1e-7  # target-twist miss at feasible states: the equality's own accuracy


def test_qp_composition_is_eq_22(chain, theta0):
    task = make_task(chain)
    ctrl = make_controller(task)
    assert [p.name for p in ctrl.pieces] == ["closed_chain", "manipulability", "rate_limit", "regularisation"]
    assert [p.name for p in ctrl.relaxed_builder.pieces] == ["closed_chain", "rate_limit", "regularisation"]


@pytest.mark.parametrize("solver", ["osqp", "daqp"])
def test_feasible_steps_hold_the_equality_without_slack(chain, theta0, solver):
    task = make_task(chain, solver=solver)
    ctrl = make_controller(task)
    for t in path(task, theta0):
        cmd = ctrl(t)
        assert cmd.status == "solved" and not cmd.relaxed and cmd.solves == 1
        assert np.linalg.norm(t.J @ cmd.thetadot - t.rhs) <= EQ_TOL
        assert np.abs(cmd.slack).max() <= SLACK_TOL
        assert np.all(np.abs(cmd.thetadot) <= task.rate_limit)
        assert cmd.equality_miss <= EQ_TOL


def test_daqp_warm_start_equals_a_cold_solve(chain, theta0):
    task = make_task(chain, solver="daqp")
    warm = make_controller(task)
    for t in path(task, theta0):
        assert np.abs(warm(t).thetadot - make_controller(task)(t).thetadot).max() <= 1e-12  # measured 1e-16


@pytest.mark.parametrize("solver", ["osqp", "daqp"])
@pytest.mark.parametrize("limit", [0.5, 0.3])
def test_qp_commands_stay_within_the_scenario_rate_limit(chain, theta0, limit, solver):
    """A task ten times too fast for the limit: the QP saturates at the limit the scenario gave
    (compared with the number itself, not with the task's copy of it) and never beyond."""
    task = make_task(chain, rate_limit=limit, solver=solver)
    cmd = make_controller(task)(start_terms(task, theta0, twist=10 * TWIST))
    assert cmd.relaxed and cmd.status == "relaxed"
    assert np.abs(cmd.thetadot).max() <= limit * (1 + 1e-12)
    assert np.abs(cmd.thetadot).max() >= limit * (1 - 1e-9)  # bang-bang: the bound is active


def test_pseudoinverse_meets_the_equality(chain, theta0):
    task = make_task(chain, method="pi")
    ctrl = make_controller(task)
    assert isinstance(ctrl, ClosedFormController) and [p.name for p in ctrl.pieces] == ["closed_chain"]
    for t in path(task, theta0, 3):
        cmd = ctrl(t)
        assert np.linalg.norm(t.J @ cmd.thetadot - t.rhs) <= 1e-12 * max(1.0, np.linalg.norm(t.rhs))
        assert cmd.equality_miss <= 1e-12


def test_gradient_projection_null_space_term_does_not_change_J_thetadot(chain, theta0):
    task = make_task(chain, method="gp", gp_gain=5.0)
    gp, pi = make_controller(task), make_controller(make_task(chain, method="pi", gp_gain=5.0))
    assert [p.name for p in gp.pieces] == ["closed_chain", "null_space_gradient"]
    for t in path(task, theta0, 3):
        a, b = gp(t), pi(t)
        d = a.thetadot - b.thetadot
        assert np.linalg.norm(d) > 1e-6  # the term is there ...
        assert np.linalg.norm(t.J @ d) <= 1e-12  # ... and invisible to the task


def test_damped_pinv_near_a_singularity(chain, theta0):
    """Below the threshold J J^T is damped: the pseudoinverse stays finite and equals the SVD formula."""
    task = make_task(chain, damping_threshold=10.0)  # every state counts as near-singular
    t = start_terms(task, theta0)
    assert t.damping > 0
    U, S, Vt = np.linalg.svd(t.J, full_matrices=False)
    expect = (Vt.T * (S / (S**2 + t.damping))) @ U.T
    assert np.abs(task.pinv(t) - expect).max() <= 1e-12


def test_unknown_controller_and_solver_are_config_errors(chain):
    with pytest.raises(ConfigError):
        make_controller(make_task(chain, method="nope"))
    with pytest.raises(ConfigError):
        make_controller(make_task(chain, solver="nope"))
    assert internal_basis(np.eye(6, 12)).shape == (12, 6)
    with pytest.raises(ConfigError, match="controller.solver"):
        make_controller(make_task(chain, solver="gurobi"))


@pytest.mark.parametrize("method, pieces, needle", [
    ("qp", ("closed_chain", "nope"), "unknown piece 'nope'"),
    ("qp", ("closed_chain", "rate_limit"), "regularisation"),  # no cost on the joint rates: singular
    ("qp", ("manipulability", "regularisation"), "task piece"),
    ("pi", ("closed_chain", "rate_limit"), "no closed form"),
    ("gp", ("null_space_gradient",), "no task piece"),
])
def test_compositions_that_cannot_work_are_config_errors(chain, method, pieces, needle):
    with pytest.raises(ConfigError, match=needle) as e:
        make_controller(make_task(chain, method=method, pieces=pieces))
    assert e.value.field == "controller.pieces"


def test_pieces_list_replaces_the_methods_own(chain, theta0):
    """The qp composition without the manipulability objective is the QP with alpha = 0."""
    t = start_terms(make_task(chain), theta0)
    a = make_controller(make_task(chain, pieces=("closed_chain", "rate_limit", "regularisation")))
    b = make_controller(make_task(chain, alpha=0.0))
    assert not a.needs_gradient and b.needs_gradient
    qa, qb = a.problem(t), b.problem(t)
    np.testing.assert_array_equal(qa.A_eq, qb.A_eq)
    assert np.all(qa.q == qb.q)  # -0.0 * grad == 0.0
    np.testing.assert_array_equal(a(t).thetadot, b(t).thetadot)


def test_make_pieces_builds_them_in_order(chain):
    names = ["regularisation", "closed_chain"]
    assert [p.name for p in make_pieces(make_task(chain), names)] == names


def test_a_state_dependent_bound_updates_the_daqp_workspace_in_place(chain, theta0):
    """A limit that changes every step (here: the rate limit scaled per step) must not rebuild
    DAQP's workspace; the warm-started in-place solve equals a cold one."""
    task = make_task(chain, solver="daqp")
    ctrl = make_controller(task)
    assert isinstance(ctrl, QPController)
    base = task.rate_limit.copy()
    models = set()
    for k, t in enumerate(path(task, theta0, 4)):
        task.rate_limit[:] = base * (1.0 + 0.1 * k)
        warm = ctrl(t)
        models.add(id(ctrl.backend.model))
        cold = make_controller(task)(t)
        assert np.abs(warm.thetadot - cold.thetadot).max() <= 1e-12
        assert np.all(np.abs(warm.thetadot) <= task.rate_limit + 1e-15)
    task.rate_limit[:] = base
    assert len(models) == 1
