"""QP solver backends: OSQP (default) and DAQP, each keeping one workspace for the whole run.

A backend solves a :class:`~mjspace.control.problem.QPProblem` and returns a
:class:`Solution`: the point and the constraint multipliers when it solved, and a verdict
that tells a proven infeasible problem ("infeasible") from a solve that ran out of
iterations ("capped") or ended otherwise without a solution ("failed"). The problem's
shapes are fixed for a run, so from the second step on a backend only updates its data in
place (costs, rows, bounds: limits that change with the state never rebuild the workspace)
and warm-starts from the previous solution.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import osqp
import scipy.sparse as sp

from ..errors import ConfigError
from .problem import QPProblem

__all__ = ["SOLVERS", "DaqpSolver", "OsqpSolver", "make_solver", "Solution", "MAX_ITER", "CHECK_EVERY", "ROW_BLOCK"]

MAX_ITER = 20000  # OSQP iterations per solve: about the 10 ms control period at ~0.45 us per iteration
CHECK_EVERY = 5  # OSQP's termination check interval [iterations]; its default 25 rounds every solve up
RHO_EVERY = 25  # OSQP's rho adaptation interval [iterations]; its default (0) times the setup: not reproducible
POLISH_REFINE = 10  # iterative refinement steps of OSQP's polish; at its default 3 polish failed on thin feasible sets
TIGHTEN = 1e-4  # where OSQP's polish fails, ADMM goes on at eps * TIGHTEN
ROW_BLOCK = 32  # OSQP's compacted rows (OsqpSolver) come in multiples of this many
_OSQP_INFTY = float(osqp.constant("OSQP_INFTY"))  # OSQP's infinity (1e30): l and u are clipped to it


@dataclass(slots=True)
class Solution:
    """One solver call. x, y_eq and y_in are None unless status is "solved"."""

    x: np.ndarray | None  # (nv,) the solution
    y_eq: np.ndarray | None  # (me,) multipliers of the equality rows (the solver's sign convention)
    y_in: np.ndarray | None  # (mi,) multipliers of the inequality rows
    status: str  # "solved" | "infeasible" | "capped" | "failed"
    iterations: int
    detail: str  # the solver's own status text


class OsqpSolver:
    """OSQP with a fixed sparsity pattern, updated in place and warm-started.

    Settings, chosen by measurement on whole closed loops with DAQP solving the same terms beside
    it (README "Controllers"): eps_abs = eps_rel = eps (1e-5), polishing on with POLISH_REFINE
    refinement steps, so the command is the exact solution on the active set ADMM found (at the
    default 3 steps polish failed on the barely feasible states where the equality leaves the
    rates little room, and ADMM alone needed up to 20,675 iterations there); termination checked
    every CHECK_EVERY iterations, rho adapted every RHO_EVERY, MAX_ITER; rho and scaling otherwise
    OSQP's defaults. A solve that reaches MAX_ITER warm-started runs once more from a fresh workspace
    (its iterations added up); "capped" means both ran out. Where polishing fails the ADMM point is
    only eps-accurate in the residuals, which a weakly curved problem (the relaxed one: mu = 1e-4)
    turns into ~eps / mu in x: ADMM then goes on from it at eps * TIGHTEN. "Solved inaccurate" is
    not a solution to command: it counts as failed.

    Rows that bind nothing (l = -inf and u = inf: a collision pair beyond the detection distance,
    an unused path row) still cost every ADMM iteration and every factorisation their entries in
    the fixed dense pattern. So a problem of more than ROW_BLOCK rows is given to OSQP as its binding
    rows, in their order, padded with loose zero rows to a multiple of ROW_BLOCK that only grows
    within a run (a new size is a new workspace); where that is not fewer rows than the problem's,
    the problem goes as it is. A loose row's multiplier is zero (OSQP's own ADMM keeps it at zero);
    where the binding rows changed since the last solve, the workspace is warm-started with the last
    x and each row's own last multiplier (_Rows.warm), as the whole problem's workspace would have it."""

    name = "osqp"

    def __init__(self, eps: float):
        self.eps = eps  # eps_abs = eps_rel
        self.solver: Any = None  # osqp.OSQP once set up
        self._shape: tuple[int, ...] = ()  # the constraint matrix's shape at setup
        self._P = _Hessian(np.zeros(0))
        self._rows = _Rows()

    def settings(self) -> dict:
        """OSQP's settings for this workspace (the keywords of osqp.OSQP.setup)."""
        return dict(
            eps_abs=self.eps,
            eps_rel=self.eps,
            polishing=True,
            warm_starting=True,
            max_iter=MAX_ITER,
            check_termination=CHECK_EVERY,
            adaptive_rho_interval=RHO_EVERY,
            polish_refine_iter=POLISH_REFINE,
            verbose=False,
        )

    def _setup(self, qp: QPProblem, A_rows: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> None:
        # Bound rows for every variable (OSQP has no separate bounds); inf is allowed.
        # Pattern: every entry of the constraint rows (J and G^T are dense), the bound identity;
        # CSC data order is column by column: the m row entries, then the bound's 1.
        m, nv = A_rows.shape
        self._shape = A_rows.shape
        rows = np.tile(np.r_[np.arange(m), 0], (nv, 1))
        rows[:, m] = m + np.arange(nv)
        indptr = np.arange(nv + 1) * (m + 1)
        self._data = np.ones((nv, m + 1))
        self._data[:, :m] = A_rows.T
        A = sp.csc_matrix((self._data.ravel().copy(), rows.ravel(), indptr), shape=(m + nv, nv))
        P = sp.csc_matrix((qp.P_diag.copy(), np.arange(nv), np.arange(nv + 1)), shape=(nv, nv))
        self._l = np.concatenate([lo, qp.lb])
        self._u = np.concatenate([hi, qp.ub])
        self.solver = osqp.OSQP()
        # Copies: OSQP 1.1 was seen writing into the arrays passed to setup (ECOSYSTEM.md).
        self.solver.setup(P, qp.q.copy(), A, self._l.copy(), self._u.copy(), **self.settings())
        self._P = _Hessian(qp.P_diag)

    def solve(self, qp: QPProblem) -> Solution:
        me, mi = qp.A_eq.shape[0], qp.A_in.shape[0]
        A_rows = np.vstack([qp.A_eq, qp.A_in]) if mi else qp.A_eq
        m = me + mi
        lo = np.concatenate([qp.b_eq, qp.l_in]) if mi else qp.b_eq
        hi = np.concatenate([qp.b_eq, qp.u_in]) if mi else qp.b_eq
        rows = self._rows
        kept = rows.choose(lo, hi)  # None: every row, as it is
        if kept is not None:
            A_rows, lo, hi = rows.compact(A_rows, lo, hi, kept)
            m = len(lo)
        if self.solver is None or A_rows.shape != self._shape:
            self._setup(qp, A_rows, lo, hi)
            if kept is not None:
                rows.warm(self.solver, kept, fresh=True)
        else:
            l, u = self._l, self._u
            l[:m], u[:m] = lo, hi
            l[m:], u[m:] = qp.lb, qp.ub
            self._data[:, :m] = A_rows.T
            Px = None
            if not self._P.same(qp.P_diag):
                self._P = _Hessian(qp.P_diag)
                Px = self._P.P.copy()
            self._update(qp.q, l, u, self._data.ravel(), Px)
            if kept is not None:
                rows.warm(self.solver, kept, fresh=False)
        info, sol = self._run()
        S = osqp.SolverStatus
        st, it = info.status_val, int(info.iter)
        if st == S.OSQP_MAX_ITER_REACHED:
            # ADMM from the last step's point and rho can stall on a degenerate vertex (circle_obstacles:
            # capped at MAX_ITER warm, solved in 430 iterations from a fresh workspace, DAQP's point to
            # 4e-14): once more from a new one.
            self._setup(qp, A_rows, lo, hi)
            info, sol = self._run()
            st, it = info.status_val, it + int(info.iter)
        if st == S.OSQP_SOLVED and info.status_polish != 1:
            tight = self.eps * TIGHTEN
            self.solver.update_settings(eps_abs=tight, eps_rel=tight)
            info, sol = self._run()
            self.solver.update_settings(eps_abs=self.eps, eps_rel=self.eps)
            st, it = info.status_val, it + int(info.iter)
        if st == S.OSQP_SOLVED:
            y = rows.solved(sol, kept, me + mi) if kept is not None else np.asarray(sol.y)[:m].copy()
            return Solution(np.asarray(sol.x).copy(), y[:me], y[me:], "solved", it, info.status)
        if st in (S.OSQP_PRIMAL_INFEASIBLE, S.OSQP_PRIMAL_INFEASIBLE_INACCURATE):
            status = "infeasible"
        elif st == S.OSQP_MAX_ITER_REACHED:
            status = "capped"
        else:
            status = "failed"
        return Solution(None, None, None, status, it, info.status)

    def _update(self, q: np.ndarray, l: np.ndarray, u: np.ndarray, Ax: np.ndarray, Px: np.ndarray | None) -> None:
        """osqp.OSQP.update(q=, l=, u=, Ax=, Px=): l and u clipped to OSQP's infinity as it does, then
        the extension's two update calls (which copy the values into the workspace). The wrapper also
        keeps copies for its derivatives (unused here) and looks its infinity up in the extension
        module on every call: half the update's cost (osqp 1.1, measured)."""
        inner = getattr(self.solver, "_solver", None)
        if inner is None:
            upd = dict(q=q.copy(), l=l, u=u, Ax=Ax.copy())
            if Px is not None:
                upd["Px"] = Px
            self.solver.update(**upd)
            return
        inner.update_data_vec(q=q, l=np.maximum(l, -_OSQP_INFTY), u=np.minimum(u, _OSQP_INFTY))
        inner.update_data_mat(P_x=Px, P_i=None, A_x=Ax, A_i=None)

    def _run(self) -> tuple[Any, Any]:
        """One OSQP solve: (info, solution), each with OSQP's own fields (status_val, iter, status_polish,
        status; x, y). osqp.OSQP.solve() also copies every info field into a new namespace, which took
        longer than a warm-started solve itself (measured 237 vs 131 us a call on a loaded machine), so
        the extension's solver that it wraps (osqp 1.x: ``_solver``) is called directly where it has one."""
        inner = getattr(self.solver, "_solver", None)
        if inner is None:
            res = self.solver.solve(raise_error=False)
            return res.info, res
        inner.solve()
        return inner.info, inner.solution


class DaqpSolver:
    """DAQP, a dense dual active-set solver: exact on this small problem and fast.

    One workspace (daqp.Model) for the whole run: each step updates the cost, the rows and
    every bound in place and starts from the previous step's active set (warm start). The
    workspace is rebuilt only when the Hessian changes or a solve failed."""

    name = "daqp"
    BIG = 1e30  # DAQP's infinity
    VERDICTS = {-1: "infeasible", -4: "capped"}  # DAQP exit flags; other negative flags: "failed"

    def __init__(self) -> None:
        try:
            import daqp
        except ImportError:
            raise ConfigError("controller.solver", "daqp is not installed", "osqp, or pip install daqp") from None
        self.daqp = daqp
        self.model: Any = None  # daqp.Model once set up
        self._details: dict[int, str] = {}  # exit flag -> Solution.detail (one string per flag, not one per solve)
        self._shape: tuple[int, ...] = ()
        self._P = _Hessian(np.zeros(0))

    def solve(self, qp: QPProblem) -> Solution:
        me, mi, nv = qp.A_eq.shape[0], qp.A_in.shape[0], qp.nv
        A = np.ascontiguousarray(np.vstack([qp.A_eq, qp.A_in]) if mi else qp.A_eq)  # (A_eq: C-ordered already)
        big, P = self.BIG, qp.P_diag
        if self.model is None or A.shape != self._shape or not self._P.same(P):
            self._shape, self._P = A.shape, _Hessian(P)
            self._bu = np.concatenate([np.minimum(qp.ub, big), qp.b_eq, np.minimum(qp.u_in, big)])
            self._bl = np.concatenate([np.maximum(qp.lb, -big), qp.b_eq, np.maximum(qp.l_in, -big)])
            e = nv + me  # the bound vectors' parts, as views written in place each step
            self._parts = (self._bu[:nv], self._bl[:nv], self._bu[nv:e], self._bl[nv:e], self._bu[e:], self._bl[e:])
            sense = np.zeros(nv + me + mi, dtype=np.int32)
            sense[nv : nv + me] = 5  # equality (active + immutable)
            self.model = self.daqp.Model()
            flag = self.model.setup(np.diag(P), qp.q.copy(), A, self._bu.copy(), self._bl.copy(), sense)
            flag = flag[0] if isinstance(flag, tuple) else flag
            if flag < 0:
                self.model = None
                return Solution(None, None, None, self.VERDICTS.get(int(flag), "failed"), 0, f"daqp setup {flag}")
        else:
            bu_x, bl_x, bu_eq, bl_eq, bu_in, bl_in = self._parts
            np.minimum(qp.ub, big, out=bu_x)
            np.maximum(qp.lb, -big, out=bl_x)
            bu_eq[:] = bl_eq[:] = qp.b_eq
            if mi:
                np.minimum(qp.u_in, big, out=bu_in)
                np.maximum(qp.l_in, -big, out=bl_in)
            # No sense given: the workspace keeps the previous step's active set (warm start). The
            # arrays are passed as they are: DAQP reads them here and writes none of them, and every
            # update passes all four, so its reference to the bound vectors is never stale.
            self.model.update(f=qp.q, A=A, bupper=self._bu, blower=self._bl)
        x, _, flag, info = self.model.solve()
        it = int(info.get("iterations", 0))
        detail = self._details.get(flag) or self._details.setdefault(flag, f"daqp exitflag {flag}")
        if flag >= 1:  # x and lam are new arrays every solve (not DAQP's workspace): kept as they are
            lam = info["lam"]  # bounds, then the equality rows, then the inequality rows
            return Solution(x, lam[nv : nv + me], lam[nv + me :], "solved", it, detail)
        self.model = None  # start the next step from a fresh workspace
        return Solution(None, None, None, self.VERDICTS.get(int(flag), "failed"), it, detail)


class _Rows:
    """Which of a problem's rows an OSQP workspace holds (OsqpSolver): the binding ones, in their order,
    padded with loose rows to `size`; and the last solution's point and multipliers, for the warm start."""

    def __init__(self) -> None:
        self.size = 0  # the compacted workspace's rows; grows only
        self.held = np.zeros(0, dtype=np.intp)  # the problem's rows the workspace holds (its last data)
        self.x: np.ndarray | None = None  # the last solution's point
        self.y = np.zeros(0)  # (m,) the last solution's multiplier of each of the problem's rows (0: loose)
        self.y_bounds = np.zeros(0)  # (nv,) and of each variable's bound row

    def choose(self, lo: np.ndarray, hi: np.ndarray) -> np.ndarray | None:
        """The rows to give OSQP (indices into the problem's), or None for all of them as they are: a
        problem of at most ROW_BLOCK rows, or one whose binding rows pad to no fewer than it has. A row
        binds unless l <= -OSQP_INFTY and u >= OSQP_INFTY (OSQP's own test of a loose row)."""
        m = len(lo)
        if m <= ROW_BLOCK or self.size >= m:
            return None
        kept = np.flatnonzero((lo > -_OSQP_INFTY) | (hi < _OSQP_INFTY))
        size = max(self.size, -(-len(kept) // ROW_BLOCK) * ROW_BLOCK)
        if size >= m:
            self.size = m  # from now on the whole problem (its size: choose returns None above)
            return None
        self.size = size
        return kept

    def compact(
        self, A: np.ndarray, lo: np.ndarray, hi: np.ndarray, kept: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The rows `kept` of (A, lo, hi), then loose zero rows up to `size`."""
        k, size = len(kept), self.size
        Ac = np.zeros((size, A.shape[1]))
        Ac[:k] = A[kept]
        lc, hc = np.full(size, -np.inf), np.full(size, np.inf)
        lc[:k], hc[:k] = lo[kept], hi[kept]
        return Ac, lc, hc

    def warm(self, solver: Any, kept: np.ndarray, fresh: bool) -> None:
        """The workspace now holds the rows `kept` (in its slots 0..k-1). Where they are not the rows it
        held at the last solve (a new workspace, or other rows binding), start it at the last solution's
        x and each kept row's own multiplier there (zero for a row loose then); before any solution, as
        it is."""
        same = not fresh and np.array_equal(kept, self.held)
        self.held = kept
        if self.x is None or same:
            return
        y = np.zeros(self.size + len(self.x))  # the rows, then the variables' bound rows
        y[: len(kept)] = self.y[kept]
        y[self.size :] = self.y_bounds
        solver.warm_start(x=self.x, y=y)

    def solved(self, sol: Any, kept: np.ndarray, m: int) -> np.ndarray:
        """Keep a solution's point and its multipliers by the problem's `m` rows (zero for a row not
        kept: loose); returns a copy of those multipliers."""
        self.x = np.asarray(sol.x).copy()
        y = np.asarray(sol.y)
        self.y, self.y_bounds = np.zeros(m), y[len(y) - len(self.x) :].copy()
        self.y[kept] = y[: len(kept)]
        return self.y.copy()


class _Hessian:
    """The Hessian diagonal a workspace was set up or last updated with, and a cheap test of a new one."""

    def __init__(self, P: np.ndarray):
        self.P, self.bytes = P.copy(), P.tobytes()

    def same(self, P: np.ndarray) -> bool:
        """Whether P is this diagonal: its bytes first (a fifth of the elementwise test's cost, and the
        usual answer), the elementwise test only where they differ (0.0 against -0.0 is the same)."""
        return P.tobytes() == self.bytes or _same(P, self.P)


def _same(a: np.ndarray, b: np.ndarray) -> bool:
    """np.array_equal(a, b) for two float arrays of one shape (the callers compare a problem's
    Hessian with the workspace's, of the same variables): its elementwise test, without the
    conversions and the shape check around it (a third of its cost)."""
    return bool((a == b).all())


SOLVERS = {"osqp": OsqpSolver, "daqp": DaqpSolver}


def make_solver(name: str, eps: float) -> DaqpSolver | OsqpSolver:
    """The QP backend named `name` ("osqp" | "daqp"); `eps` is OSQP's tolerance."""
    if name == "osqp":
        return OsqpSolver(eps)
    if name == "daqp":
        return DaqpSolver()
    raise ConfigError("controller.solver", f"unknown solver {name!r}", ", ".join(SOLVERS))
