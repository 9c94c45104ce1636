"""The paper's QP (Eq. 22), made always solvable, with OSQP (default) or DAQP.

Variables x = [thetadot (n), s+ (6), s- (6), s_n (6)]:

    min  1/2 thetadot^T W thetadot - alpha grad^T thetadot
         + rho d^T (s+ + s-) + 1/2 eps |s+|^2 + 1/2 eps |s-|^2 + 1/2 rho_n |s_n|^2
    s.t. J thetadot - G^T (s+ - s-) - U_n s_n = G^T xdot_t^d + Lambda e   (closed chain)
         -thetadot_max <= thetadot <= thetadot_max, s+ >= 0, s- >= 0       (rate limits)

With zero slack this is exactly Eq. 22. The target-twist slack s = s+ - s- carries an
exact (L1) penalty: as long as rho exceeds the equality's multipliers the slack is zero
and the paper's problem is solved exactly; when the rate limits cannot meet the equality,
the *target* moves slower or differently than asked, and the end effectors still agree on
one rigid target, so the command does not fight the welds. U_n (12 x 6) spans the
end-effector motions no target twist explains (internal motions); s_n, with a large
quadratic weight, only ever absorbs the correction of a stretched weld. d = 1, or 0 on
the angular components when only the target's position is tracked (its rotation is free).

A step is "relaxed" when the equality miss |G^T s + U_n s_n| exceeds RELAX_TOL.
"""

from __future__ import annotations

import numpy as np
import osqp
import scipy.sparse as sp

from ..errors import ConfigError
from .base import Command, TaskModel, TaskTerms

__all__ = ["QPController", "QPProblem", "build_qp", "RELAX_TOL"]

RELAX_TOL = 1e-6  # equality miss [m/s, rad/s] above which a step counts as relaxed
SLACK_QUAD = 1.0  # eps: quadratic weight keeping the slack's Hessian positive definite (DAQP)
INTERNAL_WEIGHT = 1e8  # rho_n


class QPProblem:
    """The QP's named pieces, dense, as a test can inspect them before any solver runs."""

    def __init__(self, P_diag, q, A_eq, b_eq, lb, ub, n):
        self.P_diag = P_diag  # (nv,)
        self.q = q  # (nv,)
        self.A_eq = A_eq  # (6N, nv)
        self.b_eq = b_eq  # (6N,)
        self.lb = lb  # (nv,) variable bounds (-inf where none)
        self.ub = ub
        self.n = n  # joint rates are x[:n]

    @property
    def nv(self) -> int:
        return self.P_diag.shape[0]

    def split(self, x: np.ndarray):
        """(thetadot, s, s_n) from a solution vector."""
        n = self.n
        return x[:n], x[n : n + 6] - x[n + 6 : n + 12], x[n + 12 :]


def internal_basis(G: np.ndarray) -> np.ndarray:
    """Orthonormal basis (6N, 6N - 6) of the end-effector twists orthogonal to range(G^T)."""
    Q, _ = np.linalg.qr(G.T, mode="complete")
    return Q[:, G.shape[0] :]


def build_qp(terms: TaskTerms, w_diag: np.ndarray, rate_limit: np.ndarray, alpha: float, rho: float) -> QPProblem:
    """Compose the cost, the slacked equality and the bounds from the task terms."""
    n = terms.J.shape[1]
    Un = internal_basis(terms.G)
    ni = Un.shape[1]
    d = np.ones(6)
    if terms.free_rotation:
        d[3:] = 0.0
    P_diag = np.concatenate([w_diag, np.full(12, SLACK_QUAD), np.full(ni, INTERNAL_WEIGHT)])
    g = terms.grad if terms.grad is not None else np.zeros(n)
    q = np.concatenate([-alpha * g, rho * d, rho * d, np.zeros(ni)])
    A_eq = np.hstack([terms.J, -terms.G.T, terms.G.T, -Un])
    inf = np.inf
    lb = np.concatenate([-rate_limit, np.zeros(12), np.full(ni, -inf)])
    ub = np.concatenate([rate_limit, np.full(12, inf), np.full(ni, inf)])
    return QPProblem(P_diag, q, A_eq, terms.rhs, lb, ub, n)


class _Osqp:
    """OSQP with a fixed sparsity pattern, updated in place and warm-started."""

    def __init__(self, eps: float):
        self.eps = eps
        self.solver = None

    def solve(self, qp: QPProblem):
        me, nv, n = qp.A_eq.shape[0], qp.nv, qp.n
        # Bound rows for every variable (OSQP has no separate bounds); inf is allowed.
        A_full = np.zeros((me + nv, nv))
        A_full[:me] = qp.A_eq
        A_full[me + np.arange(nv), np.arange(nv)] = 1.0
        l = np.concatenate([qp.b_eq, qp.lb])
        u = np.concatenate([qp.b_eq, qp.ub])
        if self.solver is None:
            # Pattern: every entry of the equality rows (J and G^T are dense), the bound identity.
            mask = np.zeros_like(A_full, dtype=bool)
            mask[:me] = True
            mask[me + np.arange(nv), np.arange(nv)] = True
            cols, rows = np.nonzero(mask.T)  # column-major order = CSC data order
            self._rows, self._cols = rows, cols
            indptr = np.concatenate([[0], np.cumsum(mask.sum(axis=0))])
            A = sp.csc_matrix((A_full[rows, cols].copy(), rows.copy(), indptr), shape=A_full.shape)
            P = sp.csc_matrix(sp.diags(qp.P_diag.copy()))
            self.solver = osqp.OSQP()
            # Copies: OSQP 1.1 was seen writing into the arrays passed to setup (ECOSYSTEM.md).
            self.solver.setup(P.copy(), qp.q.copy(), A.copy(), l, u, eps_abs=self.eps, eps_rel=self.eps,
                              polishing=True, warm_starting=True, verbose=False, max_iter=20000)
            self._P = qp.P_diag.copy()
        else:
            upd = dict(q=qp.q, l=l, u=u, Ax=A_full[self._rows, self._cols])
            if not np.array_equal(qp.P_diag, self._P):
                upd["Px"] = qp.P_diag.copy()
                self._P = qp.P_diag.copy()
            self.solver.update(**upd)
        res = self.solver.solve(raise_error=False)
        st = res.info.status_val
        ok = st in (osqp.SolverStatus.OSQP_SOLVED, osqp.SolverStatus.OSQP_SOLVED_INACCURATE)
        return (res.x if ok else None), res.info.status, int(res.info.iter)


class _Daqp:
    """DAQP, a dense dual active-set solver: exact on this small problem and fast."""

    def __init__(self):
        try:
            import daqp  # noqa: F401
        except ImportError:
            raise ConfigError("controller.solver", "daqp is not installed", "osqp, or pip install 'mjspace[fast]'")
        import daqp

        self.daqp = daqp
        self.x = None

    def solve(self, qp: QPProblem):
        me, nv, n = qp.A_eq.shape[0], qp.nv, qp.n
        big = 1e30
        bupper = np.concatenate([np.minimum(qp.ub, big), qp.b_eq])
        blower = np.concatenate([np.maximum(qp.lb, -big), qp.b_eq])
        sense = np.zeros(nv + me, dtype=np.int32)
        sense[nv:] = 5
        H = np.diag(qp.P_diag)
        x, _, flag, info = self.daqp.solve(H, qp.q, np.ascontiguousarray(qp.A_eq), bupper, blower, sense)
        ok = flag == 1
        return (np.asarray(x) if ok else None), f"daqp exitflag {flag}", int(info.get("iterations", 0))


class QPController:
    name = "qp"
    needs_gradient = True

    def __init__(self, task: TaskModel):
        s = task.settings
        self.task = task
        self.alpha = float(s.alpha)
        self.rho = float(s.slack_weight)
        if s.solver == "osqp":
            self.backend = _Osqp(float(s.eps))
        elif s.solver == "daqp":
            self.backend = _Daqp()
        else:
            raise ConfigError("controller.solver", f"unknown solver {s.solver!r}", "osqp, daqp")

    def __call__(self, terms: TaskTerms) -> Command:
        qp = build_qp(terms, self.task.w_diag, self.task.rate_limit, self.alpha, self.rho)
        x, status, iters = self.backend.solve(qp)
        n = qp.n
        if x is None:
            # Never crash: fall back to the minimum-norm rates scaled into the limits.
            thetadot = self.task.pinv(terms) @ terms.rhs
            peak = np.max(np.abs(thetadot) / self.task.rate_limit)
            if peak > 1.0:
                thetadot = thetadot / peak
            miss = float(np.linalg.norm(terms.J @ thetadot - terms.rhs))
            return Command(thetadot=thetadot, status="fallback", iterations=iters, equality_miss=miss,
                           relaxed=True)
        thetadot, slack, s_n = qp.split(x)
        thetadot = np.clip(thetadot, qp.lb[:n], qp.ub[:n])  # solver tolerance may overshoot a bound by ~eps
        if terms.free_rotation:
            slack = np.concatenate([slack[:3], np.zeros(3)])
        miss = float(np.linalg.norm(terms.G.T @ slack + qp.A_eq[:, n + 12 :] @ -s_n))
        relaxed = miss > RELAX_TOL
        return Command(thetadot=thetadot, status="relaxed" if relaxed else "solved", iterations=iters,
                       equality_miss=miss, relaxed=relaxed, slack=slack)
