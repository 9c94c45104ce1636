"""The /tf fast path's two compiled kernels (numba), imported only by a run that has numba
loaded already (the compiled evaluator's): ``tf_tree``'s parent-relative poses and
``tf_encoder``'s byte writes. Each gives its module's numpy form's bytes, bit for bit (tests)."""

from __future__ import annotations

import numpy as np
from numba import njit

__all__ = ["relative_poses", "fill"]


@njit(cache=True, error_model="numpy")
def relative_poses(
    xpos: np.ndarray,
    xquat: np.ndarray,
    parent: np.ndarray,
    rot: np.ndarray,
    conj_mul: np.ndarray,
    pos: np.ndarray,
    quat: np.ndarray,
) -> None:  # pragma: no cover - compiled
    """Fill pos (n, 3) and quat (n, 4) with bodies 1..n's poses in their parents (parent[i] of
    body i + 1; 0: MuJoCo's world body, the world pose as it is)."""
    rmat = np.empty(9)
    for i in range(parent.shape[0]):
        p, c = parent[i], i + 1
        if p == 0:
            for a in range(3):
                pos[i, a] = xpos[c, a]
            for a in range(4):
                quat[i, a] = xquat[c, a]
            continue
        for r in range(9):  # R(q_p), row-major
            acc = 0.0
            for k in range(16):
                acc += (xquat[p, k // 4] * xquat[p, k % 4]) * rot[r, k]
            rmat[r] = acc
        for a in range(3):  # R^T (x_c - x_p): sum over b of R[b, a] d[b], b in order
            acc = 0.0
            for b in range(3):
                acc += rmat[3 * b + a] * (xpos[c, b] - xpos[p, b])
            pos[i, a] = acc
        for r in range(4):  # conj(q_p) q_c
            acc = 0.0
            for k in range(16):
                acc += (xquat[p, k // 4] * xquat[c, k % 4]) * conj_mul[r, k]
            quat[i, r] = acc


@njit(cache=True)
def fill(
    msg: np.ndarray,
    ts_at: np.ndarray,
    ts: np.ndarray,
    pose_at: np.ndarray,
    pos: np.ndarray,
    quat: np.ndarray,
    translation_at: np.ndarray,
    rotation_at: np.ndarray,
    xyzw: np.ndarray,
) -> None:  # pragma: no cover - compiled
    """Write into msg (uint8) each frame i's timestamp bytes at ts_at[i] and its pose's doubles
    (little-endian, the host's order: TfEncoder checks) into the pose at pose_at[i]."""
    one = np.empty(1, dtype=np.float64)
    one_bytes = one.view(np.uint8)
    for i in range(pose_at.shape[0]):
        for b in range(ts.shape[0]):
            msg[ts_at[i] + b] = ts[b]
        for a in range(3):
            one[0] = pos[i, a]
            at = pose_at[i] + translation_at[a]
            for b in range(8):
                msg[at + b] = one_bytes[b]
        for a in range(4):
            one[0] = quat[i, xyzw[a]]
            at = pose_at[i] + rotation_at[a]
            for b in range(8):
                msg[at + b] = one_bytes[b]
