"""OSQP is given a problem's binding rows only (solvers.OsqpSolver, _Rows): the same solutions.

A collision avoidance problem has a row for every checked pair and path slot, most of them loose
(l = -inf, u = inf: the pair beyond the detection distance). The workspace holds the binding rows,
padded to a multiple of ROW_BLOCK. Along the QPs of a real closed loop (circle_obstacles, 2 s: 203
problems, Eq. 22's and the relaxed one's, as the loop built them), replayed through three workspaces:

- compacted (the default) and whole (every row, as before): the same verdicts, the same points to
  round-off (another factorisation order) and the same force of the rows on them, A^T y; a loose
  row's multiplier zero;
- both against DAQP's exact answer, to OSQP's polished accuracy;
- the warm start across a change of the binding rows keeps the iterations: the compacted sequence
  needs no more in total than the whole one, to 10 %; and it puts each row's multiplier in the
  row's new slot (the totals alone cannot tell: 21,890 with the multipliers left in their old
  slots, 23,650 with no warm start, against 21,715).

A problem of at most ROW_BLOCK rows, or one with no loose row, goes to OSQP as it is.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from mjspace.control import QPProblem, solvers
from mjspace.control.solvers import ROW_BLOCK, DaqpSolver, OsqpSolver
from mjspace.scenario.toml_io import load_scenario
from mjspace.sim.runner import execute

# Budgets, measured on these 203 solves: compacted against whole 2.2e-15 rad/s at most (their forces
# A^T y 7.6e-15 relative; single multipliers of three nearly parallel rows by up to 9e-8), both against
# DAQP 7.6e-13; iterations 21,715 against 24,630 (0.88). (Over the full 10 s run's 1006 solves, 2 end
# on ADMM's eps-accurate point where polish failed, and differ by up to 1.9e-4: not in this window.)
SAME_POINT = 1e-12  # [rad/s] compacted against whole
EXACT = 1e-9  # [rad/s] against DAQP
FORCE = 1e-9  # the constraints' force A^T y, relative to its largest entry
ITERATIONS = 1.10  # the compacted sequence's iterations over the whole one's


class _Whole(OsqpSolver):
    """OSQP given every row, as before the compaction."""

    def __init__(self, eps):
        super().__init__(eps)
        self._rows.choose = lambda lo, hi: None  # type: ignore[method-assign]


def _copy(qp: QPProblem, **arrays: np.ndarray) -> QPProblem:
    """A copy of qp's arrays (QPProblem's template copy), those named replaced."""
    out = QPProblem(qp.layout, template=qp)
    for name, value in arrays.items():
        setattr(out, name, value)
    return out


@pytest.fixture(scope="module")
def problems(tmp_path_factory):
    """Every problem OSQP solved in 2 s of circle_obstacles (Eq. 22 and relaxed), in order."""
    seen: list[QPProblem] = []
    solve = OsqpSolver.solve

    def capture(self, qp):
        seen.append(_copy(qp))
        return solve(self, qp)

    sc = load_scenario("circle_obstacles")
    sc = dataclasses.replace(sc, trajectory=dataclasses.replace(sc.trajectory, duration=2.0))
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(OsqpSolver, "solve", capture)
        execute(sc, tmp_path_factory.mktemp("osqp_rows"), mcap=False, rerun=False)
    return seen


def _replay(problems, make):
    """Each problem solved in order, by one workspace per problem kind (its variable count)."""
    workspaces: dict[int, object] = {}
    out = []
    for p in problems:
        if p.nv not in workspaces:
            workspaces[p.nv] = make()
        out.append(workspaces[p.nv].solve(p))
    return out, workspaces


def _loose(p: QPProblem) -> np.ndarray:
    return np.isneginf(p.l_in) & np.isposinf(p.u_in)


def test_compacted_workspace_solves_as_the_whole_problem(problems):
    assert len(problems) > 190 and all(_loose(p).sum() > ROW_BLOCK for p in problems)
    assert len({p.nv for p in problems}) == 2  # Eq. 22 and the relaxed problem
    kept = [tuple(np.flatnonzero(~_loose(p))) for p in problems]
    assert len(set(kept)) > 10  # the binding rows change along the run: the warm start's path is taken
    compact, spaces = _replay(problems, lambda: OsqpSolver(1e-5))
    whole, _ = _replay(problems, lambda: _Whole(1e-5))
    for ws in spaces.values():
        m = problems[0].A_eq.shape[0] + problems[0].A_in.shape[0]
        assert ws._shape[0] % ROW_BLOCK == 0 and ws._shape[0] < m / 2  # type: ignore[attr-defined]
    assert sum(s.status == "solved" for s in compact) > 0.95 * len(problems)
    for p, a, b in zip(problems, compact, whole):
        assert a.status == b.status
        if a.status != "solved":
            continue
        assert a.y_in is not None and b.y_in is not None and b.x is not None
        assert np.all(a.y_in[_loose(p)] == 0.0)
        assert np.max(np.abs(a.x - b.x)) <= SAME_POINT
        # the rows' force on the point, A^T y (nearly parallel path rows share their multipliers at will)
        fa, fb = p.A_eq.T @ a.y_eq + p.A_in.T @ a.y_in, p.A_eq.T @ b.y_eq + p.A_in.T @ b.y_in
        assert np.max(np.abs(fa - fb)) <= FORCE * max(1.0, np.max(np.abs(fb)))
    ratio = sum(s.iterations for s in compact) / sum(s.iterations for s in whole)
    assert ratio <= ITERATIONS, ratio


def test_compacted_workspace_against_daqp(problems):
    compact, _ = _replay(problems, lambda: OsqpSolver(1e-5))
    exact, _ = _replay(problems, DaqpSolver)
    both = [(a, b) for a, b in zip(compact, exact) if a.status == b.status == "solved"]
    assert len(both) > 0.9 * len(problems)
    for a, b in both:
        assert np.max(np.abs(a.x - b.x)) <= EXACT


def test_small_or_tight_problems_go_as_they_are(problems):
    p = problems[0]
    k = ROW_BLOCK - p.A_eq.shape[0]  # ROW_BLOCK rows in all, some of them loose
    small = _copy(p, A_in=p.A_in[:k].copy(), l_in=p.l_in[:k].copy(), u_in=p.u_in[:k].copy())
    assert _loose(small).any()
    tight = _copy(p, l_in=np.where(_loose(p), -1e3, p.l_in))  # every row binds
    for q in (small, tight):
        ws = OsqpSolver(1e-5)
        sol = ws.solve(q)
        assert ws._shape == (q.A_eq.shape[0] + q.A_in.shape[0], q.nv)
        assert sol.status == "solved"


def test_a_loose_row_is_osqps_own_test(problems):
    """OSQP clips l and u to its infinity: a row beyond it on both sides is loose there too."""
    p = problems[0]
    big = solvers._OSQP_INFTY
    beyond = _copy(p, l_in=np.where(_loose(p), -2 * big, p.l_in), u_in=np.where(_loose(p), 2 * big, p.u_in))
    a, b = OsqpSolver(1e-5), OsqpSolver(1e-5)
    sa, sb = a.solve(p), b.solve(beyond)
    assert a._shape == b._shape and a._shape[0] < p.A_in.shape[0]
    assert sa.x is not None and sb.x is not None and np.array_equal(sa.x, sb.x)


def test_the_warm_start_gives_each_row_its_own_multiplier(problems):
    """Where the binding rows change, each row's multiplier follows it to its new slot: a row before an
    active one is let go (the active row moves up a slot), and its last multiplier is where it now is."""
    me = problems[0].A_eq.shape[0]
    for p in problems:  # the first with an active inequality row after its first binding one
        ws = OsqpSolver(1e-5)
        first = ws.solve(p)
        binding = np.flatnonzero(~_loose(p))
        if first.status == "solved" and first.y_in is not None:
            active = [i for i in binding[1:] if first.y_in[i] != 0.0]
            if active:
                break
    else:
        pytest.fail("no problem with an active inequality row after its first binding one")
    assert first.y_eq is not None and first.y_in is not None
    i = active[0]
    dropped = int(binding[0])  # the first binding inequality row, before i
    second = _copy(p)
    second.l_in[dropped], second.u_in[dropped] = -np.inf, np.inf
    given: list[tuple[np.ndarray, np.ndarray]] = []
    warm_start = ws.solver.warm_start

    def spy(x, y):
        given.append((np.array(x), np.array(y)))
        return warm_start(x=x, y=y)

    ws.solver.warm_start = spy
    assert ws.solve(second).status == "solved"
    ((x, y),) = given
    kept = np.flatnonzero(np.r_[np.ones(me, bool), ~_loose(second)])
    assert np.array_equal(x, first.x)
    slot = int(np.flatnonzero(kept == me + i)[0])
    assert slot == me + int(np.flatnonzero(binding == i)[0]) - 1  # moved up a slot
    assert y[slot] == first.y_in[i]
    assert np.array_equal(y[:me], first.y_eq)
    assert len(y) == ws._shape[0] + p.nv  # the rows, then the variables' bound rows


def test_a_row_bounded_above_only_is_kept(problems):
    """A loose row given only an upper bound binds: here one that cuts off the solution without it."""
    p = problems[0]
    free = OsqpSolver(1e-5).solve(p)
    assert free.status == "solved" and free.x is not None
    r = int(np.flatnonzero(_loose(p))[0])
    a = np.zeros(p.nv)
    a[0] = 1.0  # the first joint rate
    cut = _copy(p)
    cut.A_in[r], cut.u_in[r] = a, free.x[0] - 0.01
    got, want = OsqpSolver(1e-5).solve(cut), _Whole(1e-5).solve(cut)
    assert got.status == want.status == "solved" and got.x is not None and want.x is not None
    assert got.x[0] <= cut.u_in[r] + 1e-9
    assert np.max(np.abs(got.x - want.x)) <= SAME_POINT
