"""The paper's QP (Eq. 22), made always solvable, with DAQP (default) or OSQP.

Variables x = [thetadot (n), s+ (6), s- (6), n+ (6), n- (6)]:

    min  1/2 thetadot^T W thetadot - alpha grad^T thetadot
         + rho d^T (s+ + s-) + rho_n 1^T (n+ + n-) + 1/2 eps |slacks|^2
    s.t. J thetadot - G^T (s+ - s-) - U_n (n+ - n-) = G^T xdot_t^d + Lambda e   (closed chain)
         -thetadot_max <= thetadot <= thetadot_max, all slacks >= 0             (rate limits)

With zero slack this is exactly Eq. 22. The target-twist slack s = s+ - s- carries an
exact (L1) penalty: as long as rho exceeds the equality's multipliers the slack is zero
and the paper's problem is solved exactly; when the rate limits cannot meet the equality,
the *target* moves slower or differently than asked, and the end effectors still agree on
one rigid target, so the command does not fight the welds. U_n (12 x 6) spans the
end-effector motions no target twist explains (internal motions); s_n = n+ - n-, with an
exact penalty 100 times heavier, only ever absorbs the correction of a stretched weld. Both
penalties must be L1: with a quadratic internal penalty a large miss was cheaper to put
into internal motion than into the target's twist, and the commands then fought the welds
(measured: joint rates 35 % above the limit and momentum jumps of 1e-6 kg m/s). d = 1, or 0 on
the angular components when only the target's position is tracked (its rotation is free).

A step is "relaxed" when the equality miss |G^T s + U_n s_n| exceeds RELAX_TOL.
"""

from __future__ import annotations

import math

import numpy as np
import osqp
import scipy.sparse as sp

from ..errors import ConfigError
from .task import Command, TaskModel, TaskTerms

__all__ = ["QPController", "QPProblem", "build_qp", "RELAX_TOL"]

RELAX_TOL = 1e-6  # equality miss [m/s, rad/s] above which a step counts as relaxed
SLACK_QUAD = 1.0  # eps: quadratic weight keeping the slack's Hessian positive definite (DAQP)
INTERNAL_RATIO = 100.0  # rho_n / rho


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
        ni = (x.shape[0] - n - 12) // 2
        return x[:n], x[n : n + 6] - x[n + 6 : n + 12], x[n + 12 : n + 12 + ni] - x[n + 12 + ni :]


def internal_basis(G: np.ndarray) -> np.ndarray:
    """Orthonormal basis (6N, 6N - 6) of the end-effector twists orthogonal to range(G^T)."""
    Q, _ = np.linalg.qr(G.T, mode="complete")
    return Q[:, G.shape[0] :]


def build_qp(
    terms: TaskTerms,
    w_diag: np.ndarray,
    rate_limit: np.ndarray,
    alpha: float,
    rho: float,
    internal: np.ndarray | None = None,
) -> QPProblem:
    """Compose the cost, the slacked equality and the bounds from the task terms.

    `internal` is internal_basis(terms.G) if the caller has it already (the controller caches it).
    """
    n = terms.J.shape[1]
    Un = internal_basis(terms.G) if internal is None else internal
    ni = Un.shape[1]
    d = np.ones(6)
    if terms.free_rotation:
        d[3:] = 0.0
    P_diag = np.concatenate([w_diag, np.full(12 + 2 * ni, SLACK_QUAD)])
    g = terms.grad if terms.grad is not None else np.zeros(n)
    rho_n = INTERNAL_RATIO * rho
    q = np.concatenate([-alpha * g, rho * d, rho * d, np.full(2 * ni, rho_n)])
    A_eq = np.hstack([terms.J, -terms.G.T, terms.G.T, -Un, Un])
    inf = np.inf
    lb = np.concatenate([-rate_limit, np.zeros(12 + 2 * ni)])
    ub = np.concatenate([rate_limit, np.full(12 + 2 * ni, inf)])
    return QPProblem(P_diag, q, A_eq, terms.rhs, lb, ub, n)


class _Builder:
    """build_qp for a stream of steps: the constant pieces (cost diagonal, bounds, the G and U_n
    columns while the goal attitude holds) are made once; a step fills J, the gradient and rhs."""

    def __init__(self, w_diag, rate_limit, alpha, rho):
        self.w_diag, self.rate_limit, self.alpha, self.rho = w_diag, rate_limit, alpha, rho
        self._G = None
        self._free = None

    def __call__(self, terms: TaskTerms) -> QPProblem:
        G = terms.G
        n = terms.J.shape[1]
        if self._G is None or self._free != terms.free_rotation or not (G is self._G or np.array_equal(G, self._G)):
            tmpl = build_qp(terms, self.w_diag, self.rate_limit, self.alpha, self.rho)
            self._G, self._free, self._tmpl = G, terms.free_rotation, tmpl
            self._q_tail = tmpl.q[n:].copy()
            self._A = tmpl.A_eq.copy()
        t = self._tmpl
        A_eq = self._A.copy()
        A_eq[:, :n] = terms.J
        if terms.grad is None:
            q = np.concatenate([np.zeros(n), self._q_tail])
        else:
            q = np.concatenate([(-self.alpha) * terms.grad, self._q_tail])
        return QPProblem(t.P_diag, q, A_eq, terms.rhs, t.lb, t.ub, n)


class _Osqp:
    """OSQP with a fixed sparsity pattern, updated in place and warm-started.

    Measured on the circle: at the default weights (rho 1e6, rho_n 1e8) OSQP's relative
    tolerances are relative to |q| ~ 1e8, ADMM needs thousands of iterations and often hits
    max_iter (the controller then falls back to the scaled pseudoinverse), and a "solved"
    polish can stop at a feasible but suboptimal point (tests/test_controllers.py). DAQP
    solves the same QP exactly in 1-2 warm-started iterations."""

    name = "osqp"

    def __init__(self, eps: float, polishing: bool = True):
        self.eps = eps
        self.polishing = polishing
        self.solver = None

    def solve(self, qp: QPProblem):
        me, nv = qp.A_eq.shape[0], qp.nv
        if self.solver is None or qp.A_eq.shape != self._shape:
            # Bound rows for every variable (OSQP has no separate bounds); inf is allowed.
            # Pattern: every entry of the equality rows (J and G^T are dense), the bound identity;
            # CSC data order is column by column: the me equality entries, then the bound's 1.
            self._shape = qp.A_eq.shape
            rows = np.concatenate([np.arange(me), [0]])
            rows = np.tile(rows, (nv, 1))
            rows[:, me] = me + np.arange(nv)
            indptr = np.arange(nv + 1) * (me + 1)
            self._data = np.ones((nv, me + 1))
            self._data[:, :me] = qp.A_eq.T
            A = sp.csc_matrix((self._data.ravel().copy(), rows.ravel(), indptr), shape=(me + nv, nv))
            P = sp.csc_matrix(sp.diags(qp.P_diag.copy()))
            self._l = np.concatenate([qp.b_eq, qp.lb])
            self._u = np.concatenate([qp.b_eq, qp.ub])
            self.solver = osqp.OSQP()
            # Copies: OSQP 1.1 was seen writing into the arrays passed to setup (ECOSYSTEM.md).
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
            l[:me] = qp.b_eq
            u[:me] = qp.b_eq
            l[me:] = qp.lb
            u[me:] = qp.ub
            self._data[:, :me] = qp.A_eq.T
            upd = dict(q=qp.q.copy(), l=l.copy(), u=u.copy(), Ax=self._data.ravel().copy())
            if not np.array_equal(qp.P_diag, self._P):
                upd["Px"] = qp.P_diag.copy()
                self._P = qp.P_diag.copy()
            self.solver.update(**upd)
        res = self.solver.solve(raise_error=False)
        st = res.info.status_val
        ok = st in (osqp.SolverStatus.OSQP_SOLVED, osqp.SolverStatus.OSQP_SOLVED_INACCURATE)
        return (res.x if ok else None), res.info.status, int(res.info.iter)


class _Daqp:
    """DAQP, a dense dual active-set solver: exact on this small problem and fast.

    One workspace (daqp.Model) for the whole run; each step updates the data and starts
    from the previous step's active set (warm start)."""

    name = "daqp"
    BIG = 1e30  # DAQP's infinity

    def __init__(self):
        try:
            import daqp
        except ImportError:
            raise ConfigError("controller.solver", "daqp is not installed", "osqp, or pip install daqp") from None
        self.daqp = daqp
        self.model = None

    def solve(self, qp: QPProblem):
        me, nv = qp.A_eq.shape[0], qp.nv
        A = np.ascontiguousarray(qp.A_eq)
        if (
            self.model is None
            or qp.A_eq.shape != self._shape
            or not np.array_equal(qp.P_diag, self._P)
            or not (np.array_equal(qp.lb, self._lb) and np.array_equal(qp.ub, self._ub))
        ):
            big = self.BIG
            self._shape, self._P, self._lb, self._ub = qp.A_eq.shape, qp.P_diag.copy(), qp.lb.copy(), qp.ub.copy()
            self._bu = np.concatenate([np.minimum(qp.ub, big), qp.b_eq])
            self._bl = np.concatenate([np.maximum(qp.lb, -big), qp.b_eq])
            sense = np.zeros(nv + me, dtype=np.int32)
            sense[nv:] = 5  # equality (active + immutable)
            self.model = self.daqp.Model()
            flag = self.model.setup(np.diag(qp.P_diag), qp.q.copy(), A, self._bu.copy(), self._bl.copy(), sense)
            flag = flag[0] if isinstance(flag, tuple) else flag
            if flag < 0:
                self.model = None
                return None, f"daqp setup exitflag {flag}", 0
        else:
            self._bu[nv:] = qp.b_eq
            self._bl[nv:] = qp.b_eq
            # No sense given: the workspace keeps the previous step's active set (warm start).
            self.model.update(f=qp.q.copy(), A=A, bupper=self._bu.copy(), blower=self._bl.copy())
        x, _, flag, info = self.model.solve()
        ok = flag >= 1
        if not ok:
            self.model = None  # start the next step from a fresh workspace
        return (np.asarray(x).copy() if ok else None), f"daqp exitflag {flag}", int(info.get("iterations", 0))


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
        self._build = _Builder(task.w_diag, task.rate_limit, self.alpha, self.rho)
        self.last_qp: QPProblem | None = None  # the problem of the last step, for inspection

    def problem(self, terms: TaskTerms) -> QPProblem:
        """The QP this controller solves for `terms` (equal to build_qp's)."""
        return self._build(terms)

    def __call__(self, terms: TaskTerms) -> Command:
        qp = self.last_qp = self._build(terms)
        x, status, iters = self.backend.solve(qp)
        n = qp.n
        if x is None:
            # Never crash: fall back to the minimum-norm rates scaled into the limits.
            thetadot = self.task.pinv(terms) @ terms.rhs
            peak = np.max(np.abs(thetadot) / self.task.rate_limit)
            if peak > 1.0:
                thetadot = thetadot / peak
            miss = float(np.linalg.norm(terms.J @ thetadot - terms.rhs))
            return Command(thetadot=thetadot, status="fallback", iterations=iters, equality_miss=miss, relaxed=True)
        thetadot, slack, s_n = qp.split(x)
        # solver tolerance may overshoot a bound by ~eps
        thetadot = np.minimum(np.maximum(thetadot, qp.lb[:n]), qp.ub[:n])
        if terms.free_rotation:
            slack = np.concatenate([slack[:3], np.zeros(3)])
        ni = s_n.shape[0]
        r = qp.A_eq[:, n + 6 : n + 12] @ slack + qp.A_eq[:, n + 12 + ni :] @ s_n  # G^T s + U_n s_n
        miss = math.sqrt(float(r @ r))
        relaxed = miss > RELAX_TOL
        return Command(
            thetadot=thetadot,
            status="relaxed" if relaxed else "solved",
            iterations=iters,
            equality_miss=miss,
            relaxed=relaxed,
            slack=slack,
        )
