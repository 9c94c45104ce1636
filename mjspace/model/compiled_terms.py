"""TaskModel.terms' arithmetic compiled with numba (:mod:`.compiled_kernels` for the notation):
the end-effector pose error and rhs towards a reference, and the whole step's model in one call
(:func:`chain_terms`). Same formulas as TaskModel.terms' numpy lines; equal to round-off (tests).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from .compiled_kernels import chain_gradient, chain_state, cross3, mm, mm_t, point_form

__all__ = ["chain_terms", "pose_terms", "rotation_vector"]


@njit(cache=True, error_model="numpy")
def rotation_vector(R: np.ndarray) -> tuple[float, float, float]:  # pragma: no cover - compiled
    """lie.so3_log of one rotation by evaluator.rotation_vectors' route (Shepperd, w >= 0)."""
    a00, a01, a02, a10, a11, a12, a20, a21, a22 = (
        R[0, 0], R[0, 1], R[0, 2], R[1, 0], R[1, 1], R[1, 2], R[2, 0], R[2, 1], R[2, 2]
    )  # fmt: skip
    tr = a00 + a11 + a22
    if tr >= a00 and tr >= a11 and tr >= a22:
        r = math.sqrt(max(1.0 + tr, 1e-300))
        t = 2.0 * r
        w, x, y, z = 0.5 * r, (a21 - a12) / t, (a02 - a20) / t, (a10 - a01) / t
    else:
        cand = (1.0 + tr, 1.0 + 2.0 * a00 - tr, 1.0 + 2.0 * a11 - tr, 1.0 + 2.0 * a22 - tr)
        i = 0
        for j in range(1, 4):
            if cand[j] > cand[i]:
                i = j
        r = math.sqrt(max(cand[i], 1e-300))
        h, t = 0.5 * r, 2.0 * r
        if i == 1:
            w, x, y, z = (a21 - a12) / t, h, (a01 + a10) / t, (a02 + a20) / t
        elif i == 2:
            w, x, y, z = (a02 - a20) / t, (a01 + a10) / t, h, (a12 + a21) / t
        else:
            w, x, y, z = (a10 - a01) / t, (a02 + a20) / t, (a12 + a21) / t, h
        if w < 0:
            w, x, y, z = -w, -x, -y, -z
    nq = math.sqrt(w * w + x * x + y * y + z * z)
    w, x, y, z = w / nq, x / nq, y / nq, z / nq
    sv = math.sqrt(x * x + y * y + z * z)
    k = 2.0 / max(w, 1e-300) if sv < 1e-12 else 2.0 * math.atan2(sv, w) / sv
    return k * x, k * y, k * z


@njit(cache=True, error_model="numpy")
def pose_terms(
    ee_p: np.ndarray,
    ee_R: np.ndarray,
    ref_p: np.ndarray,
    R_goal: np.ndarray,
    twist: np.ndarray,
    grasp_p: np.ndarray,
    grasp_R: np.ndarray,
    gain: float,
) -> tuple[np.ndarray, np.ndarray]:  # pragma: no cover - compiled
    """(e, rhs) of TaskModel.terms: e (6N,) the end-effector pose error towards T_goal tTe_i
    (position [m], rotation vector [rad]), rhs = G^T twist + gain e at the goal attitude."""
    N = grasp_p.shape[0]
    e = np.empty(6 * N)
    rhs = np.empty(6 * N)
    v, w = twist[:3], twist[3:]
    for i in range(N):
        r = np.zeros(3)  # R_goal grasp_p_i: the grasp point relative to the target centre
        for a in range(3):
            for b in range(3):
                r[a] += R_goal[a, b] * grasp_p[i, b]
        Rd = mm(R_goal, grasp_R[i])
        for a in range(3):
            e[6 * i + a] = ref_p[a] + r[a] - ee_p[i, a]
        E = mm_t(Rd, ee_R[i])
        ex, ey, ez = rotation_vector(E)
        e[6 * i + 3], e[6 * i + 4], e[6 * i + 5] = ex, ey, ez
        wxr = cross3(w, r)  # T(r) [v; w] = [v + w x r; w]
        for a in range(3):
            rhs[6 * i + a] = v[a] + wxr[a] + gain * e[6 * i + a]
            rhs[6 * i + 3 + a] = w[a] + gain * e[6 * i + 3 + a]
    return e, rhs


@njit(cache=True, error_model="numpy")
def chain_terms(
    base_p: np.ndarray,
    base_R: np.ndarray,
    theta: np.ndarray,
    consts: tuple,
    grasp_R: np.ndarray,
    w_diag: np.ndarray,
    w2: np.ndarray,
    arm_of: np.ndarray,
    ns: int,
    ref_p: np.ndarray,
    R_ref: np.ndarray,
    free_rotation: bool,
    twist: np.ndarray,
    gain: float,
    u: np.ndarray,
    index_s: bool,
    need_gradient: bool,
) -> tuple:  # pragma: no cover - compiled
    """chain_state, then at that state the pose error and rhs towards the reference (the
    goal attitude is the state's own target's when free_rotation), m^s along u, H_bc and,
    if asked for, the index's total rate gradient: TaskModel.terms' arithmetic in one call.

    Returns chain_state's tuple followed by (R_goal, e, rhs, ms, Hb, grad, ok_grad)."""
    X, S, Xi, H, LI, K, Js, T6, J, r, GT, JJt, L, Z, Y, M, mw, lam, ok = chain_state(
        base_p, base_R, theta, consts, w_diag, ns
    )
    chi, grasp_p = consts[7], consts[8]
    N, n = chi.shape
    ee_p = X[:, ns - 2, :3, 3].copy()
    ee_R = X[:, ns - 2, :3, :3].copy()
    R_goal = X[0, ns - 1, :3, :3].copy() if free_rotation else R_ref
    e, rhs = pose_terms(ee_p, ee_R, ref_p, R_goal, twist, grasp_p, grasp_R, gain)
    s = 0.0
    for a in range(6):
        for b in range(6):
            s += u[a] * M[a, b] * u[b]
    Tb = np.zeros((6, 6))
    point_form(Tb, -base_p)  # origin twist from [v_b at r_b; w_b]
    Hb = mm(S[n], Tb)
    grad = np.zeros(n)
    ok_grad = ok
    if need_gradient and ok:
        _, g_xb, g_th, ok_grad = chain_gradient(
            J, Y, Z, L, M, T6, ee_p, r, Xi, H, K, S, LI, Js, w2, chi, arm_of, index_s, u
        )
        for j in range(n):
            grad[j] = g_th[j] - (g_xb[3] * K[3, j] + g_xb[4] * K[4, j] + g_xb[5] * K[5, j])
    out = (X, S, Xi, H, LI, K, Js, T6, J, r, GT, JJt, L, Z, Y, M, mw, lam, ok)
    return out + (R_goal, e, rhs, 1.0 / math.sqrt(s), Hb, grad, ok_grad)
