"""The smallest joint-rate limit that could meet the closed-chain equality at a state.

    r* = min_{thetadot, t} t   s.t.   J thetadot = rhs,   -t <= thetadot_i <= t

a small linear program. When r* exceeds the rate limit, no controller can meet Eq. 22b at that
step; the QP then relaxes. Solved by DAQP (the controller's dual active-set solver, with its
proximal-point iterations for a problem without curvature): its vertex meets the equality to
round-off (2e-15 at the circle's hardest state against HiGHS's 2.2e-9, which stops at its
feasibility tolerance), at 20 to 150 us instead of HiGHS's 2.4 ms through scipy; the two agree
to 8.2e-10 relative over 1206 states of six runs (README "Throughput"). Where DAQP gives no
optimum (rows that are dependent or contradict each other) HiGHS decides, and NaN means the
equality has no solution. Used by the paper's diagnostics at every tenth state and, behind
``controller.feasibility_lp``, at every step.
"""

from __future__ import annotations

import numpy as np

__all__ = ["min_max_rate", "LP_RTOL"]

# r* counts as above a limit when r* > limit (1 + LP_RTOL): the solvers meet the constraints to
# about 1e-7 (HiGHS; DAQP to round-off), so closer than 1e-6 the LP cannot tell.
LP_RTOL = 1e-6
_BIG = 1e30  # DAQP's infinity
_PRIMAL_TOL = 1e-12  # DAQP's constraint tolerance: at its default 1e-6, r* came out up to 4.6e-7 low


def min_max_rate(J: np.ndarray, rhs: np.ndarray) -> float:
    """r* [rad/s] for task Jacobian J (m, n) and right-hand side rhs (m,); nan if the LP has no solution."""
    solved = _daqp_lp(J, rhs)
    return solved[0] if solved is not None else _highs_lp(J, rhs)


def _daqp_lp(J: np.ndarray, rhs: np.ndarray) -> tuple[float, np.ndarray] | None:
    """(r*, thetadot) by DAQP, or None where it stops without an optimum."""
    import daqp

    m, n = J.shape
    # variables [thetadot (n), t]; rows: J thetadot = rhs (equality), thetadot_i - t <= 0, -thetadot_i - t <= 0
    A = np.zeros((m + 2 * n, n + 1))
    A[:m, :n] = J
    A[m : m + n, :n] = np.eye(n)
    A[m + n :, :n] = -np.eye(n)
    A[m:, n] = -1.0
    bu = np.concatenate([rhs, np.zeros(2 * n)])
    bl = np.concatenate([rhs, np.full(2 * n, -_BIG)])
    sense = np.zeros(m + 2 * n, dtype=np.int32)
    sense[:m] = 5  # equality (active + immutable)
    f = np.zeros(n + 1)
    f[-1] = 1.0
    x, _, flag, _ = daqp.solve(np.zeros((n + 1, n + 1)), f, A, bu, bl, sense, primal_tol=_PRIMAL_TOL, eps_prox=1e-4)
    if flag != 1:
        return None
    return float(x[-1]), np.asarray(x[:n])


def _highs_lp(J: np.ndarray, rhs: np.ndarray) -> float:
    """r* by HiGHS through scipy; nan if the LP has no solution."""
    from scipy.optimize import linprog  # only here: scipy.optimize is ~20 MB resident

    m, n = J.shape
    c = np.zeros(n + 1)
    c[-1] = 1.0
    A_eq = np.hstack([J, np.zeros((m, 1))])
    eye = np.eye(n)
    A_ub = np.vstack([np.hstack([eye, -np.ones((n, 1))]), np.hstack([-eye, -np.ones((n, 1))])])
    b_ub = np.zeros(2 * n)
    bounds = [(None, None)] * n + [(0, None)]
    res = linprog(c, A_ub=A_ub, b_ub=b_ub, A_eq=A_eq, b_eq=rhs, bounds=bounds, method="highs")
    return float(res.x[-1]) if res.status == 0 else float("nan")
