"""The compiled part of :mod:`.broad_phase`: the bounding capsules' distances and the pairs a running
minimum still needs (numba; loaded only by runs with the compiled evaluator)."""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from .broad_phase import MARGIN

__all__ = ["pair_bounds", "unsettled"]

_PARALLEL = 1e-10  # sin^2 of the angle below which two segments are measured as parallel


@njit(cache=True, error_model="numpy")
def pair_bounds(
    xpos: np.ndarray,
    xmat: np.ndarray,
    axis: np.ndarray,
    half: np.ndarray,
    radius: np.ndarray,
    g1: np.ndarray,
    g2: np.ndarray,
) -> np.ndarray:  # pragma: no cover - compiled
    """(P,) [m] a lower bound of each pair's distance (negative: they may overlap): geoms g1[i], g2[i]
    at world positions xpos (ngeom, 3) and attitudes xmat (ngeom, 9, row-major), their bounding
    capsules (axis, half, radius: :func:`bounding_capsules`)."""
    out = np.empty(g1.size)
    for i in range(g1.size):
        a, b = g1[i], g2[i]
        if axis[a] == -2 or axis[b] == -2:
            out[i] = -np.inf
            continue
        # each segment's start point p and direction u (end - start): the axis is column k of the attitude
        ka, kb = axis[a], axis[b]
        ua0 = 2.0 * xmat[a, ka] * half[a] if ka >= 0 else 0.0
        ua1 = 2.0 * xmat[a, 3 + ka] * half[a] if ka >= 0 else 0.0
        ua2 = 2.0 * xmat[a, 6 + ka] * half[a] if ka >= 0 else 0.0
        ub0 = 2.0 * xmat[b, kb] * half[b] if kb >= 0 else 0.0
        ub1 = 2.0 * xmat[b, 3 + kb] * half[b] if kb >= 0 else 0.0
        ub2 = 2.0 * xmat[b, 6 + kb] * half[b] if kb >= 0 else 0.0
        # r = p_a - p_b, p = centre - u / 2
        r0 = (xpos[a, 0] - 0.5 * ua0) - (xpos[b, 0] - 0.5 * ub0)
        r1 = (xpos[a, 1] - 0.5 * ua1) - (xpos[b, 1] - 0.5 * ub1)
        r2 = (xpos[a, 2] - 0.5 * ua2) - (xpos[b, 2] - 0.5 * ub2)
        out[i] = _segment_distance(r0, r1, r2, ua0, ua1, ua2, ub0, ub1, ub2) - radius[a] - radius[b]
    return out


@njit(cache=True, error_model="numpy")
def _segment_distance(r0, r1, r2, d0, d1, d2, e0, e1, e2) -> float:  # pragma: no cover - compiled
    """Distance [m] between the segments p + s d and q + t e, s, t in [0, 1], r = p - q (Ericson,
    Real-Time Collision Detection, 5.1.9), nearly parallel ones as parallel."""
    a = d0 * d0 + d1 * d1 + d2 * d2
    e = e0 * e0 + e1 * e1 + e2 * e2
    f = e0 * r0 + e1 * r1 + e2 * r2
    s = t = 0.0
    if a <= 0.0 and e <= 0.0:
        pass
    elif a <= 0.0:
        t = min(max(f / e, 0.0), 1.0)
    else:
        c = d0 * r0 + d1 * r1 + d2 * r2
        if e <= 0.0:
            s = min(max(-c / a, 0.0), 1.0)
        else:
            b = d0 * e0 + d1 * e1 + d2 * e2
            denom = a * e - b * b
            s = min(max((b * f - c * e) / denom, 0.0), 1.0) if denom > _PARALLEL * a * e else 0.0
            t = (b * s + f) / e
            if t < 0.0:
                t, s = 0.0, min(max(-c / a, 0.0), 1.0)
            elif t > 1.0:
                t, s = 1.0, min(max((b - c) / a, 0.0), 1.0)
    w0, w1, w2 = r0 + s * d0 - t * e0, r1 + s * d1 - t * e1, r2 + s * d2 - t * e2
    return math.sqrt(w0 * w0 + w1 * w1 + w2 * w2)


@njit(cache=True, error_model="numpy")
def unsettled(
    bounds: np.ndarray, low: np.ndarray, distmax: float, near: float, skip: int
) -> np.ndarray:  # pragma: no cover
    """The pairs (indices, ascending) whose distance could be below distmax and below either `near`
    (a distance measured at this state) or their own smallest so far `low` [m], by their `bounds`
    less MARGIN; `skip`: a pair already measured. The others' distances change neither a running
    minimum nor the state's closest pair."""
    out = np.empty(bounds.size, dtype=np.int64)
    k = 0
    for i in range(bounds.size):
        b = bounds[i] - MARGIN
        if i != skip and b < distmax and (b <= near or b < low[i]):
            out[k] = i
            k += 1
    return out[:k]
