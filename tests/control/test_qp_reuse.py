"""What the QP step re-uses across steps gives the same numbers as building it afresh, bit for bit.

- a builder's problem starts as a copy of its empty problem (fewer calls than allocating it), in
  which the pieces' constant parts are written once: the same arrays, signed zeros included, as the
  pieces writing all of their parts into a newly allocated QPProblem each step;
- OSQP is updated and solved through its extension's solver object (osqp.OSQP.solve() also copies
  every info field into a namespace, its update() keeps copies for derivatives and looks its
  infinity up on every call): the same points, multipliers, verdicts and iterations as the
  public update() and solve() along a warm-started sequence, including the relaxed problem's;
- DAQP is updated with the problem's arrays and its own bound vectors as they are (it reads them
  in update() and writes none of them): the same points, multipliers, verdicts and iterations as
  a workspace handed copies of every array, along the same sequences.
"""

from __future__ import annotations

import numpy as np
from controller_states import make_task, path

from mjspace.control import QPProblem, make_controller
from mjspace.control.solvers import DaqpSolver, OsqpSolver

ARRAYS = ("P_diag", "q", "A_eq", "b_eq", "A_in", "l_in", "u_in", "lb", "ub")


class _PublicOnly:
    """An osqp.OSQP seen through its public methods only (no ``_solver``)."""

    def __init__(self, solver):
        self._wrapped = solver

    def __getattr__(self, name):
        if name == "_solver":
            raise AttributeError(name)
        return getattr(self._wrapped, name)


def _fresh(builder, terms) -> QPProblem:
    """Each piece writing all of its part for `terms` into a newly allocated problem, in piece order: its
    constant part (Piece.constant, which the builder writes once into its empty problem), then the rest."""
    qp = QPProblem(builder.layout)
    for p in builder.pieces:
        p.layout = builder.layout
        p.constant(qp)
        p.contribute(terms, qp)
    return qp


def test_a_built_problem_equals_one_allocated_afresh(chain, theta0):
    # tight limits: the relaxed problem is built on infeasible states too
    for limit in (0.5, 0.05):
        task = make_task(chain, rate_limit=limit, solver="daqp")
        ctrl = make_controller(task)
        for t in path(task, theta0, 4):
            for builder in (ctrl.builder, ctrl.relaxed_builder):
                got, want = builder(t), _fresh(builder, t)
                for name in ARRAYS:
                    a, b = getattr(got, name), getattr(want, name)
                    assert a.shape == b.shape and np.array_equal(a, b), name
                    assert np.array_equal(np.signbit(a), np.signbit(b)), name  # -0.0 kept as it is


def test_osqp_through_its_extension_equals_its_public_solve(chain, theta0):
    for limit in (0.5, 0.05):
        task = make_task(chain, rate_limit=limit, solver="osqp")
        ctrl = make_controller(task)
        direct, public = OsqpSolver(float(task.settings.eps)), OsqpSolver(float(task.settings.eps))
        states = path(task, theta0, 5)
        for builder in (ctrl.builder, ctrl.relaxed_builder):
            for k, t in enumerate(states):
                qp = builder(t)
                a = direct.solve(qp)
                b = public.solve(qp)
                if k == 0:
                    assert hasattr(direct.solver, "_solver"), "osqp.OSQP no longer wraps an extension solver"
                    public.solver = _PublicOnly(public.solver)
                assert (a.status, a.iterations, a.detail) == (b.status, b.iterations, b.detail)
                for u, v in ((a.x, b.x), (a.y_eq, b.y_eq), (a.y_in, b.y_in)):
                    assert (u is None and v is None) or np.array_equal(u, v)


class _CopiedInputs:
    """A daqp.Model whose update() is handed copies of every array (what DaqpSolver did before)."""

    def __init__(self, model):
        self._wrapped = model

    def update(self, **arrays):
        return self._wrapped.update(**{k: np.array(v, copy=True) for k, v in arrays.items()})

    def solve(self):
        return self._wrapped.solve()


def test_daqp_on_the_arrays_as_they_are_equals_daqp_on_copies(chain, theta0):
    for limit in (0.5, 0.05):
        task = make_task(chain, rate_limit=limit, solver="daqp")
        ctrl = make_controller(task)
        states = path(task, theta0, 5)
        for builder in (ctrl.builder, ctrl.relaxed_builder):
            direct, copied = DaqpSolver(), DaqpSolver()
            for t in states:
                qp = builder(t)
                kept = {name: getattr(qp, name).copy() for name in ARRAYS}
                a, b = direct.solve(qp), copied.solve(qp)
                if copied.model is not None and not isinstance(copied.model, _CopiedInputs):  # set up anew
                    copied.model = _CopiedInputs(copied.model)  # its next updates are handed copies
                assert (a.status, a.iterations, a.detail) == (b.status, b.iterations, b.detail)
                for u, v in ((a.x, b.x), (a.y_eq, b.y_eq), (a.y_in, b.y_in)):
                    assert (u is None and v is None) or np.array_equal(u, v)
                for name in ARRAYS:  # DAQP wrote into none of the problem's arrays
                    assert np.array_equal(getattr(qp, name), kept[name]), name


def test_osqp_capped_warm_runs_again_from_a_fresh_workspace(chain, theta0, monkeypatch):
    """A warm start that runs out of iterations (on circle_obstacles: MAX_ITER warm, 430 from a fresh
    workspace) is solved once more from a new workspace: here a warm start poisoned far from the
    solution, with MAX_ITER a few checks above the fresh workspace's count, must give the fresh
    workspace's point bit for bit, both runs' iterations added up."""
    from mjspace.control import solvers

    task = make_task(chain, rate_limit=0.5, solver="osqp")
    qp = make_controller(task).builder(path(task, theta0, 1)[0])
    eps = float(task.settings.eps)
    fresh = OsqpSolver(eps).solve(qp)
    assert fresh.status == "solved"
    monkeypatch.setattr(solvers, "MAX_ITER", fresh.iterations + 5 * solvers.CHECK_EVERY)
    s = OsqpSolver(eps)
    assert s.solve(qp).iterations == fresh.iterations  # a workspace set up under the new cap
    m = qp.A_eq.shape[0] + qp.A_in.shape[0] + qp.nv
    s.solver.warm_start(x=np.full(qp.nv, 1e6), y=np.full(m, 1e6))
    again = s.solve(qp)
    assert again.status == "solved", again.detail
    assert again.iterations == solvers.MAX_ITER + fresh.iterations  # the capped warm run, then the fresh one
    assert np.array_equal(again.x, fresh.x) and np.array_equal(again.y_in, fresh.y_in)
