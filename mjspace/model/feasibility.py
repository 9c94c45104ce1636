"""The smallest joint-rate limit that could meet the closed-chain equality at a state.

    r* = min_{thetadot, t} t   s.t.   J thetadot = rhs,   -t <= thetadot_i <= t

a small linear program (HiGHS through scipy). When r* exceeds the rate limit, no
controller can meet Eq. 22b at that step; the QP then relaxes. Behind the scenario flag
``controller.feasibility_lp`` (it costs about a millisecond per step).
"""

from __future__ import annotations

import numpy as np

__all__ = ["min_max_rate", "LP_RTOL"]

# r* counts as above a limit when r* > limit (1 + LP_RTOL): HiGHS meets its constraints to
# about 1e-7, so closer than 1e-6 the LP cannot tell.
LP_RTOL = 1e-6


def min_max_rate(J: np.ndarray, rhs: np.ndarray) -> float:
    """r* [rad/s] for task Jacobian J (m, n) and right-hand side rhs (m,); nan if the LP fails."""
    from scipy.optimize import linprog  # only with controller.feasibility_lp: scipy.optimize is ~20 MB resident

    m, n = J.shape
    # variables [thetadot (n), t]; minimise t
    c = np.zeros(n + 1)
    c[-1] = 1.0
    A_eq = np.hstack([J, np.zeros((m, 1))])
    eye = np.eye(n)
    A_ub = np.vstack([np.hstack([eye, -np.ones((n, 1))]), np.hstack([-eye, -np.ones((n, 1))])])
    b_ub = np.zeros(2 * n)
    bounds = [(None, None)] * n + [(0, None)]
    res = linprog(c, A_ub=A_ub, b_ub=b_ub, A_eq=A_eq, b_eq=rhs, bounds=bounds, method="highs")
    return float(res.x[-1]) if res.status == 0 else float("nan")
