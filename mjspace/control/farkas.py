"""A Farkas certificate: multipliers that prove a QP's constraints have no common point.

For the constraints A_eq x = b_eq, l_in <= A_in x <= u_in, lb <= x <= ub and any multipliers
(y, z), every feasible x has w^T x = y^T b_eq + z^T A_in x with w = A_eq^T y + A_in^T z; so
w^T x lies in [-h_box(-w), h_box(w)] and y^T b_eq + z^T A_in x in [y^T b_eq - h_in(-z),
y^T b_eq + h_in(z)], h the support functions of the box and of the inequality bounds. If
the two intervals are disjoint, no x is feasible. The QP controller takes (y, z) from the
relaxed problem's solution, whose multipliers of the task rows approach such a certificate
wherever Eq. 22 is infeasible.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from .problem import QPProblem

__all__ = ["farkas_margin", "support_sums", "ROUND_OFF", "Supports"]

ROUND_OFF = 1e-9  # relative margin for the round-off in the sums below

# (v, lo, hi) -> (max of v^T x, max of -v^T x) over lo <= x <= hi: support_sums, or its compiled twin
# (compiled_supports.support_sums, bit for bit the same, with the compiled evaluator)
Supports = Callable[[np.ndarray, np.ndarray, np.ndarray], tuple[float, float]]


def support_sums(v: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> tuple[float, float]:
    """(max of v^T x, max of -v^T x) over lo <= x <= hi, in one pass over the rows V = (v, -v): inf where an
    unbounded side has v != 0. Each term is max(v hi, v lo); 0 * inf (v = 0 on an unbounded side) is nan
    there and contributes nothing. (A row's sum is numpy's 1-D sum of that row, bit for bit.)"""
    V = np.empty((2, v.shape[0]))  # (np.stack's own result, without its checks: a fifth of its cost)
    V[0] = v
    np.negative(v, out=V[1])
    t = V * hi
    np.maximum(t, np.multiply(V, lo, out=V), out=t)
    t[np.isnan(t)] = 0.0
    a, b = t.sum(axis=1).tolist()
    return a, b


def farkas_margin(
    qp: QPProblem, y_eq: np.ndarray, y_in: np.ndarray, drop: slice | None = None, supports: Supports | None = None
) -> float:
    """How far (y_eq, y_in) proves qp's constraints infeasible, with the columns `drop` fixed at zero
    (the relaxed problem's miss variables: what is left is Eq. 22's constraints). Positive: proven,
    after a margin of ROUND_OFF of the terms; -inf when an unbounded variable or row defeats it.
    `supports`: the support sums' implementation (None: support_sums, under np.errstate)."""
    w = y_eq @ qp.A_eq
    if y_in.size:
        w = w + y_in @ qp.A_in
    if drop is not None:
        w[drop] = 0.0  # a variable fixed at zero adds nothing to w^T x
    beta = float(y_eq @ qp.b_eq)
    if supports is None:
        with np.errstate(invalid="ignore"):
            box_w, box_minus_w = support_sums(w, qp.lb, qp.ub)  # over the bounds, for w and -w
            in_minus_y, in_y = support_sums(-y_in, qp.l_in, qp.u_in) if y_in.size else (0.0, 0.0)
    else:  # (a compiled twin raises no floating-point warnings)
        box_w, box_minus_w = supports(w, qp.lb, qp.ub)
        in_minus_y, in_y = supports(-y_in, qp.l_in, qp.u_in) if y_in.size else (0.0, 0.0)
    upper = box_w + in_minus_y  # bounds beta from above if feasible
    lower = box_minus_w + in_y  # and -beta
    above = beta - upper - ROUND_OFF * (abs(beta) + abs(upper))
    below = -beta - lower - ROUND_OFF * (abs(beta) + abs(lower))
    return max(above, below)  # -inf if both sides are unbounded
