"""QP solver backends: DAQP (default) and OSQP, each keeping one workspace for the whole run.

A backend solves a :class:`~mjspace.control.problem.QPProblem` and returns (x or None,
status text, iterations). The problem's shapes are fixed for a run, so from the second
step on a backend only updates its data in place (costs, rows, bounds: limits that change
with the state never rebuild the workspace) and warm-starts from the previous solution.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import osqp
import scipy.sparse as sp

from ..errors import ConfigError
from .problem import QPProblem

__all__ = ["SOLVERS", "DaqpSolver", "OsqpSolver", "make_solver", "Solution"]

Solution = tuple[np.ndarray | None, str, int]  # (x or None, status, iterations)


class OsqpSolver:
    """OSQP with a fixed sparsity pattern, updated in place and warm-started.

    Measured on the circle: at the default weights (rho 1e6, rho_n 1e8) OSQP's relative
    tolerances are relative to |q| ~ 1e8, ADMM needs thousands of iterations and often hits
    max_iter (the controller then falls back to the scaled pseudoinverse), and a "solved"
    polish can stop at a feasible but suboptimal point (tests/control/test_controllers.py). DAQP
    solves the same QP exactly in 1-2 warm-started iterations."""

    name = "osqp"

    def __init__(self, eps: float, polishing: bool = True):
        self.eps = eps  # eps_abs = eps_rel
        self.polishing = polishing
        self.solver: Any = None  # osqp.OSQP once set up
        self._shape: tuple[int, ...] = ()  # the constraint matrix's shape at setup
        self._P = np.zeros(0)

    def solve(self, qp: QPProblem) -> Solution:
        A_rows = np.vstack([qp.A_eq, qp.A_in]) if qp.A_in.shape[0] else qp.A_eq
        m, nv = A_rows.shape
        lo = np.concatenate([qp.b_eq, qp.l_in]) if qp.A_in.shape[0] else qp.b_eq
        hi = np.concatenate([qp.b_eq, qp.u_in]) if qp.A_in.shape[0] else qp.b_eq
        if self.solver is None or A_rows.shape != self._shape:
            # Bound rows for every variable (OSQP has no separate bounds); inf is allowed.
            # Pattern: every entry of the constraint rows (J and G^T are dense), the bound identity;
            # CSC data order is column by column: the m row entries, then the bound's 1.
            self._shape = A_rows.shape
            rows = np.concatenate([np.arange(m), [0]])
            rows = np.tile(rows, (nv, 1))
            rows[:, m] = m + np.arange(nv)
            indptr = np.arange(nv + 1) * (m + 1)
            self._data = np.ones((nv, m + 1))
            self._data[:, :m] = A_rows.T
            A = sp.csc_matrix((self._data.ravel().copy(), rows.ravel(), indptr), shape=(m + nv, nv))
            P = sp.csc_matrix(sp.diags(qp.P_diag.copy()))
            self._l = np.concatenate([lo, qp.lb])
            self._u = np.concatenate([hi, qp.ub])
            self.solver = osqp.OSQP()
            # Copies: OSQP 1.1 was seen writing into the arrays passed to setup.
            self.solver.setup(
                P.copy(),
                qp.q.copy(),
                A.copy(),
                self._l.copy(),
                self._u.copy(),
                eps_abs=self.eps,
                eps_rel=self.eps,
                polishing=self.polishing,
                warm_starting=True,
                verbose=False,
                max_iter=20000,
            )
            self._P = qp.P_diag.copy()
        else:
            l, u = self._l, self._u
            l[:m] = lo
            u[:m] = hi
            l[m:] = qp.lb
            u[m:] = qp.ub
            self._data[:, :m] = A_rows.T
            upd = dict(q=qp.q.copy(), l=l.copy(), u=u.copy(), Ax=self._data.ravel().copy())
            if not np.array_equal(qp.P_diag, self._P):
                upd["Px"] = qp.P_diag.copy()
                self._P = qp.P_diag.copy()
            self.solver.update(**upd)
        res = self.solver.solve(raise_error=False)
        st = res.info.status_val
        ok = st in (osqp.SolverStatus.OSQP_SOLVED, osqp.SolverStatus.OSQP_SOLVED_INACCURATE)
        return (res.x if ok else None), res.info.status, int(res.info.iter)


class DaqpSolver:
    """DAQP, a dense dual active-set solver: exact on this small problem and fast.

    One workspace (daqp.Model) for the whole run: each step updates the cost, the rows and
    every bound in place and starts from the previous step's active set (warm start). The
    workspace is rebuilt only when the Hessian changes or a solve failed."""

    name = "daqp"
    BIG = 1e30  # DAQP's infinity

    def __init__(self) -> None:
        try:
            import daqp
        except ImportError:
            raise ConfigError("controller.solver", "daqp is not installed", "osqp, or pip install daqp") from None
        self.daqp = daqp
        self.model: Any = None  # daqp.Model once set up
        self._shape: tuple[int, ...] = ()
        self._P = np.zeros(0)

    def solve(self, qp: QPProblem) -> Solution:
        me, mi, nv = qp.A_eq.shape[0], qp.A_in.shape[0], qp.nv
        A = np.ascontiguousarray(np.vstack([qp.A_eq, qp.A_in]) if mi else qp.A_eq)
        big = self.BIG
        if self.model is None or A.shape != self._shape or not np.array_equal(qp.P_diag, self._P):
            self._shape, self._P = A.shape, qp.P_diag.copy()
            self._bu = np.concatenate([np.minimum(qp.ub, big), qp.b_eq, np.minimum(qp.u_in, big)])
            self._bl = np.concatenate([np.maximum(qp.lb, -big), qp.b_eq, np.maximum(qp.l_in, -big)])
            sense = np.zeros(nv + me + mi, dtype=np.int32)
            sense[nv : nv + me] = 5  # equality (active + immutable)
            self.model = self.daqp.Model()
            flag = self.model.setup(np.diag(qp.P_diag), qp.q.copy(), A, self._bu.copy(), self._bl.copy(), sense)
            flag = flag[0] if isinstance(flag, tuple) else flag
            if flag < 0:
                self.model = None
                return None, f"daqp setup exitflag {flag}", 0
        else:
            bu, bl = self._bu, self._bl
            bu[:nv], bl[:nv] = np.minimum(qp.ub, big), np.maximum(qp.lb, -big)
            bu[nv : nv + me] = qp.b_eq
            bl[nv : nv + me] = qp.b_eq
            bu[nv + me :], bl[nv + me :] = np.minimum(qp.u_in, big), np.maximum(qp.l_in, -big)
            # No sense given: the workspace keeps the previous step's active set (warm start).
            self.model.update(f=qp.q.copy(), A=A, bupper=bu.copy(), blower=bl.copy())
        x, _, flag, info = self.model.solve()
        ok = flag >= 1
        if not ok:
            self.model = None  # start the next step from a fresh workspace
        return (np.asarray(x).copy() if ok else None), f"daqp exitflag {flag}", int(info.get("iterations", 0))


SOLVERS = {"daqp": DaqpSolver, "osqp": OsqpSolver}


def make_solver(name: str, eps: float) -> DaqpSolver | OsqpSolver:
    """The QP backend named `name` ("daqp" | "osqp"); `eps` is OSQP's tolerance."""
    if name == "osqp":
        return OsqpSolver(eps)
    if name == "daqp":
        return DaqpSolver()
    raise ConfigError("controller.solver", f"unknown solver {name!r}", ", ".join(SOLVERS))
