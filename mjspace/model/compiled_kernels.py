"""The online path's arithmetic compiled with numba: :mod:`.evaluator`'s spatial-vector
algorithms, written as loops over the bodies and joints.

Same formulas as ChainEvaluator (see its module comment for the derivation), in the same
notation, so the two can be read side by side; they agree to round-off (tests). What
differs is only the order of the floating-point operations (the frames are a sequential
product, not Hillis-Steele; small Cholesky factorisations and triangular solves are loops).
numba compiles each kernel once per machine and keeps it in its on-disk cache (the first
compile takes about half a minute to two minutes on a 2-core machine; later processes load it
in about a second). IEEE arithmetic (``error_model="numpy"``): a division by zero gives inf or
NaN as in numpy, never an exception; the callers check the factorisations' flags.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

__all__ = ["chain_maps", "chain_state", "chain_gradient", "cross3", "mm", "mm_t", "point_form"]


@njit(cache=True, error_model="numpy")
def _cholesky(A: np.ndarray) -> tuple[np.ndarray, bool]:  # pragma: no cover - compiled
    """Lower Cholesky factor of a small symmetric matrix; (L, ok)."""
    m = A.shape[0]
    L = np.zeros((m, m))
    for j in range(m):
        s = A[j, j]
        for k in range(j):
            s -= L[j, k] * L[j, k]
        if not s > 0.0:
            return L, False
        d = math.sqrt(s)
        L[j, j] = d
        for i in range(j + 1, m):
            t = A[i, j]
            for k in range(j):
                t -= L[i, k] * L[j, k]
            L[i, j] = t / d
    return L, True


@njit(cache=True, error_model="numpy")
def mm(A: np.ndarray, B: np.ndarray) -> np.ndarray:  # pragma: no cover - compiled
    """A @ B by loops (BLAS's call overhead dominates at these sizes)."""
    m, k = A.shape
    n = B.shape[1]
    C = np.zeros((m, n))
    for i in range(m):
        for p in range(k):
            a = A[i, p]
            for j in range(n):
                C[i, j] += a * B[p, j]
    return C


@njit(cache=True, error_model="numpy")
def mm_t(A: np.ndarray, B: np.ndarray) -> np.ndarray:  # pragma: no cover - compiled
    """A @ B.T by loops."""
    m, k = A.shape
    n = B.shape[0]
    C = np.empty((m, n))
    for i in range(m):
        for j in range(n):
            t = 0.0
            for p in range(k):
                t += A[i, p] * B[j, p]
            C[i, j] = t
    return C


@njit(cache=True, error_model="numpy")
def _mt_m(A: np.ndarray, B: np.ndarray) -> np.ndarray:  # pragma: no cover - compiled
    """A.T @ B by loops."""
    k, m = A.shape
    n = B.shape[1]
    C = np.zeros((m, n))
    for p in range(k):
        for i in range(m):
            a = A[p, i]
            for j in range(n):
                C[i, j] += a * B[p, j]
    return C


@njit(cache=True, error_model="numpy")
def _cho_solve(L: np.ndarray, B: np.ndarray) -> np.ndarray:  # pragma: no cover - compiled
    """(L L^T)^-1 B for a lower Cholesky factor L and B (m, k)."""
    m, k = B.shape
    X = B.copy()
    for c in range(k):
        for i in range(m):  # forward: L y = b
            t = X[i, c]
            for j in range(i):
                t -= L[i, j] * X[j, c]
            X[i, c] = t / L[i, i]
        for i in range(m - 1, -1, -1):  # back: L^T x = y
            t = X[i, c]
            for j in range(i + 1, m):
                t -= L[j, i] * X[j, c]
            X[i, c] = t / L[i, i]
    return X


@njit(cache=True, error_model="numpy")
def _frames(base_p, base_R, theta, Kmat, jslot, offset, N, ns):  # pragma: no cover - compiled
    """(N, ns, 4, 4) frames: per arm base, then base * local_1 * ... * local_k."""
    nl = ns - 1
    coef = np.zeros((N * nl, 3))
    coef[:, 0] = 1.0
    for j in range(jslot.shape[0]):
        th = theta[j] + offset[j]
        coef[jslot[j], 1] = math.cos(th)
        coef[jslot[j], 2] = math.sin(th)
    X = np.zeros((N, ns, 4, 4))
    loc = np.empty((4, 4))
    for e in range(N):
        for a in range(3):
            for b in range(3):
                X[e, 0, a, b] = base_R[a, b]
            X[e, 0, a, 3] = base_p[a]
        X[e, 0, 3, 3] = 1.0
        for k in range(nl):
            s = e * nl + k
            c0, c1, c2 = coef[s, 0], coef[s, 1], coef[s, 2]
            for q in range(16):
                loc[q // 4, q % 4] = c0 * Kmat[s, 0, q] + c1 * Kmat[s, 1, q] + c2 * Kmat[s, 2, q]
            for a in range(4):
                for b in range(4):
                    t = 0.0
                    for q in range(4):
                        t += X[e, k, a, q] * loc[q, b]
                    X[e, k + 1, a, b] = t
    return X


@njit(cache=True, error_model="numpy")
def _composites(Xf, body_slot, E, DL):  # pragma: no cover - compiled
    """(n + 1, 6, 6) composite spatial inertias about the origin from the bodies' pseudo-inertias."""
    nb = body_slot.shape[0]
    Ew = np.empty((nb, 16))
    TE = np.empty((4, 4))
    for i in range(nb):
        T = Xf[body_slot[i]]
        for a in range(4):
            for b in range(4):
                t = 0.0
                for q in range(4):
                    t += T[a, q] * E[i, q, b]
                TE[a, b] = t
        for a in range(4):
            for b in range(4):
                t = 0.0
                for q in range(4):
                    t += TE[a, q] * T[b, q]
                Ew[i, 4 * a + b] = t
    C = mm(DL, Ew)
    S = np.zeros((C.shape[0], 6, 6))
    for r in range(C.shape[0]):
        c = C[r].reshape(4, 4)
        m, h0, h1, h2 = c[3, 3], c[0, 3], c[1, 3], c[2, 3]
        tr = c[0, 0] + c[1, 1] + c[2, 2]
        for a in range(3):
            S[r, a, a] = m
            for b in range(3):
                S[r, 3 + a, 3 + b] = -c[a, b]
            S[r, 3 + a, 3 + a] += tr
        # -[h]x top right, [h]x bottom left
        S[r, 0, 4], S[r, 0, 5], S[r, 1, 3] = h2, -h1, -h2
        S[r, 1, 5], S[r, 2, 3], S[r, 2, 4] = h0, h1, -h0
        S[r, 4, 0], S[r, 5, 0], S[r, 3, 1] = h2, -h1, -h2
        S[r, 5, 1], S[r, 3, 2], S[r, 4, 2] = h0, h1, -h0
    return S


@njit(cache=True, error_model="numpy")
def point_form(T6: np.ndarray, p: np.ndarray) -> None:  # pragma: no cover - compiled
    """T(p) = [[I, -[p]x], [0, I]] into T6 (6, 6)."""
    for a in range(6):
        T6[a, a] = 1.0
    T6[0, 4], T6[0, 5], T6[1, 3] = p[2], -p[1], -p[2]
    T6[1, 5], T6[2, 3], T6[2, 4] = p[0], p[1], -p[0]


@njit(cache=True, error_model="numpy")
def _twists(Xf, link_slot, S):  # pragma: no cover - compiled
    """Joint twists Xi (n, 6) = (p x z; z) and momenta per unit joint rate H_j = S_j Xi_j."""
    n = link_slot.shape[0]
    Xi = np.empty((n, 6))
    H = np.empty((n, 6))
    for j in range(n):
        Tl = Xf[link_slot[j]]
        z0, z1, z2, p0, p1, p2 = Tl[0, 2], Tl[1, 2], Tl[2, 2], Tl[0, 3], Tl[1, 3], Tl[2, 3]
        Xi[j, 0], Xi[j, 1], Xi[j, 2] = p1 * z2 - p2 * z1, p2 * z0 - p0 * z2, p0 * z1 - p1 * z0
        Xi[j, 3], Xi[j, 4], Xi[j, 5] = z0, z1, z2
        for a in range(6):
            t = 0.0
            for b in range(6):
                t += S[j, a, b] * Xi[j, b]
            H[j, a] = t
    return Xi, H


@njit(cache=True, error_model="numpy")
def _jacobian(X, Xi, K, chi, grasp_p, ns):  # pragma: no cover - compiled
    """Js (N, 6, n) spatial, r (N, 3) grasp points, T6 (2N, 6, 6) point maps, J (6N, n), G^T (6N, 6)."""
    N, n = chi.shape
    Js = np.empty((N, 6, n))
    for e in range(N):
        for a in range(6):
            for j in range(n):
                Js[e, a, j] = chi[e, j] * Xi[j, a] - K[a, j]
    r = mm_t(grasp_p, X[0, ns - 1, :3, :3].copy())
    T6 = np.zeros((2 * N, 6, 6))
    for e in range(N):
        point_form(T6[e], X[e, ns - 2, :3, 3])
        point_form(T6[N + e], r[e])
    J = np.empty((6 * N, n))
    GT = np.empty((6 * N, 6))
    for e in range(N):
        J[6 * e : 6 * e + 6] = mm(T6[e], Js[e])
        GT[6 * e : 6 * e + 6] = T6[N + e]
    return Js, r, T6, J, GT


@njit(cache=True, error_model="numpy")
def _manipulability(J, GT, w_diag):  # pragma: no cover - compiled
    """JJt, its factor L (ok), Z = (J J^T)^-1 G^T, Y = J^T Z, M = Y^T W^2 Y, m^w (0 if M is not PD)."""
    JJt = mm_t(J, J)
    L, ok = _cholesky(JJt)
    Z = _cho_solve(L, GT)
    Y = _mt_m(J, Z)
    A = Y.copy()
    for j in range(Y.shape[0]):
        A[j] *= w_diag[j]
    M = _mt_m(A, A)
    LM, ok_m = _cholesky(M)
    mw = 0.0
    if ok_m:
        pd = 1.0
        for a in range(6):
            pd *= LM[a, a]
        mw = 1.0 / pd
    return JJt, L, ok, Z, Y, M, mw


@njit(cache=True, error_model="numpy")
def chain_state(
    base_p: np.ndarray, base_R: np.ndarray, theta: np.ndarray, consts: tuple, w_diag: np.ndarray, ns: int
) -> tuple:  # pragma: no cover - compiled
    """ChainEvaluator.state followed by .manipulability, in one call.

    Returns (frames, S, Xi, H, LI, K, Js, T6, J, r, GT, JJt, L, Z, Y, M, mw, lam_min, ok):
    mw = det(M)^-1/2 (0 when M is not positive definite), lam_min the smallest eigenvalue
    of J J^T; ok False means a factorisation failed (S_tot or J J^T not positive definite):
    the arrays after it are then meaningless (IEEE inf/NaN, no exception) and the numpy path
    must take over. consts: ChainEvaluator's constant maps (Kmat, jslot, offset, body_slot, E,
    DL, link_slot, chi, grasp_p), CompiledChainEvaluator.consts."""
    Kmat, jslot, offset, body_slot, E, DL, link_slot, chi, grasp_p = consts
    N = chi.shape[0]
    X = _frames(base_p, base_R, theta, Kmat, jslot, offset, N, ns)
    Xf = X.reshape(N * ns, 4, 4)
    S = _composites(Xf, body_slot, E, DL)
    Xi, H = _twists(Xf, link_slot, S)
    LI, ok_s = _cholesky(S[S.shape[0] - 1])
    K = _cho_solve(LI, H.T.copy())
    Js, r, T6, J, GT = _jacobian(X, Xi, K, chi, grasp_p, ns)
    JJt, L, ok_j, Z, Y, M, mw = _manipulability(J, GT, w_diag)
    ok = ok_s and ok_j
    lam_min = np.linalg.eigvalsh(JJt)[0] if ok else 0.0
    return X, S, Xi, H, LI, K, Js, T6, J, r, GT, JJt, L, Z, Y, M, mw, lam_min, ok


@njit(cache=True, error_model="numpy")
def chain_maps(
    base_p: np.ndarray, base_R: np.ndarray, theta: np.ndarray, consts: tuple, ns: int
) -> tuple:  # pragma: no cover - compiled
    """chain_state's frames X (B, N, ns, 4, 4), joint twists Xi (B, n, 6), composite terms H (B, n, 6),
    K = S_tot^-1 H^T (B, 6, n) and system inertia S_tot (B, 6, 6) at the joint vectors theta (B, n),
    the base at (base_p, base_R), by chain_state's own steps (so bit for bit its frames, Xi, H, K and
    S[-1]) and nothing after them: the kinematic plant's model pass, the servo model's differences
    and the geometry's look-ahead states; ok False if a factorisation failed."""
    Kmat, jslot, offset, body_slot, E, DL, link_slot, chi, grasp_p = consts
    N = chi.shape[0]
    B, n = theta.shape
    X_out = np.empty((B, N, ns, 4, 4))
    Xi_out, H_out = np.empty((B, n, 6)), np.empty((B, n, 6))
    K_out, S_out = np.empty((B, 6, n)), np.empty((B, 6, 6))
    ok = True
    for i in range(B):
        X = _frames(base_p, base_R, theta[i], Kmat, jslot, offset, N, ns)
        X_out[i] = X
        Xf = X.reshape(N * ns, 4, 4)
        S = _composites(Xf, body_slot, E, DL)
        Xi, H = _twists(Xf, link_slot, S)
        LI, ok_s = _cholesky(S[S.shape[0] - 1])
        Xi_out[i], H_out[i] = Xi, H
        K_out[i] = _cho_solve(LI, H.T.copy())
        S_out[i] = S[S.shape[0] - 1]
        ok = ok and ok_s
    return X_out, Xi_out, H_out, K_out, S_out, ok


@njit(cache=True, error_model="numpy")
def _vee(Q):  # pragma: no cover - compiled
    """x with <[x]x, Q> = x . vee(Q) for a 3 x 3 Q."""
    return np.array([Q[2, 1] - Q[1, 2], Q[0, 2] - Q[2, 0], Q[1, 0] - Q[0, 1]])


@njit(cache=True, error_model="numpy")
def cross3(a: np.ndarray, b: np.ndarray) -> np.ndarray:  # pragma: no cover - compiled
    """a x b of two 3-vectors."""
    return np.array([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]])


@njit(cache=True, error_model="numpy")
def _index_terms(M, Y, w2, index_s, u):  # pragma: no cover - compiled
    """(m, scale, dm/dx_b, Gam, ok) of the index: dm = scale dF/2 with F = <Phi, M>, Gam = W^2 Y Phi."""
    n = Y.shape[0]
    g_xb = np.zeros(6)
    if index_s:  # Phi = u u^T
        Mu = np.zeros(6)
        for a in range(6):
            for b in range(6):
                Mu[a] += M[a, b] * u[b]
        s = 0.0
        for a in range(6):
            s += u[a] * Mu[a]
        scale = -(s**-1.5)
        g_xb[3:] = -scale * (cross3(u[:3], Mu[:3]) + cross3(u[3:], Mu[3:]))
        Gam = np.empty((n, 6))
        for j in range(n):
            yu = 0.0
            for b in range(6):
                yu += Y[j, b] * u[b]
            for b in range(6):
                Gam[j, b] = (w2[j] * yu) * u[b]
        return s**-0.5, scale, g_xb, Gam, True
    LM, ok = _cholesky(M)  # Phi = M^-1
    pd = 1.0
    for a in range(6):
        pd *= LM[a, a]
    WY = Y.copy()
    for j in range(n):
        WY[j] *= w2[j]
    Gam = _cho_solve(LM, WY.T.copy()).T.copy()  # W^2 Y M^-1
    return 1.0 / pd, -1.0 / pd, g_xb, Gam, ok


@njit(cache=True, error_model="numpy")
def _joint_partials(Cc, Xi, H, Lam, Psi, S, arm_of):  # pragma: no cover - compiled
    """f (n, 6) with f_k = <ad(e_c), Q_k>: Q_k = Q1_k - S_k (Phi_k + Phi_k^T), where
    Q1_k = sum_{j >= k, same arm} (Cc_j xi_j^T + H_j Lam_j^T), Phi_k = Psi - sum_{j < k, same arm} Lam_j xi_j^T."""
    n = Xi.shape[0]
    f = np.empty((n, 6))
    Q = np.empty((6, 6))
    Phi = np.empty((6, 6))
    for k in range(n):
        Q[:] = 0.0
        Phi[:] = Psi
        for j in range(n):
            if arm_of[j] != arm_of[k]:
                continue
            if j >= k:
                for a in range(6):
                    for b in range(6):
                        Q[a, b] += Cc[a, j] * Xi[j, b] + H[j, a] * Lam[b, j]
            else:
                for a in range(6):
                    for b in range(6):
                        Phi[a, b] -= Lam[a, j] * Xi[j, b]
        for a in range(6):  # Q -= S_k (Phi + Phi^T)
            for b in range(6):
                t = 0.0
                for q in range(6):
                    t += S[k, a, q] * (Phi[q, b] + Phi[b, q])
                Q[a, b] -= t
        # ad(v; w) = [[[w]x, [v]x], [0, [w]x]]
        f[k, 0] = Q[2, 4] - Q[1, 5]
        f[k, 1] = Q[0, 5] - Q[2, 3]
        f[k, 2] = Q[1, 3] - Q[0, 4]
        f[k, 3] = Q[2, 1] - Q[1, 2] + Q[5, 4] - Q[4, 5]
        f[k, 4] = Q[0, 2] - Q[2, 0] + Q[3, 5] - Q[5, 3]
        f[k, 5] = Q[1, 0] - Q[0, 1] + Q[4, 3] - Q[3, 4]
    return f


@njit(cache=True, error_model="numpy")
def chain_gradient(
    J: np.ndarray,
    Y: np.ndarray,
    Z: np.ndarray,
    L: np.ndarray,
    M: np.ndarray,
    T6: np.ndarray,
    pe: np.ndarray,
    r: np.ndarray,
    Xi: np.ndarray,
    H: np.ndarray,
    K: np.ndarray,
    S: np.ndarray,
    LI: np.ndarray,
    Js: np.ndarray,
    w2: np.ndarray,
    chi: np.ndarray,
    arm_of: np.ndarray,
    index_s: bool,
    u: np.ndarray,
) -> tuple:  # pragma: no cover - compiled
    """ChainEvaluator.gradient: (m, dm/dx_b (6,), dm/dtheta (n,), ok); ok False when M is not
    positive definite for m^w (the numpy path then answers)."""
    N, n = chi.shape
    m, scale, g_xb, Gam, ok = _index_terms(M, Y, w2, index_s, u)
    if not ok:
        return 0.0, g_xb, np.zeros(n), False
    Aa = _cho_solve(L, mm(J, Gam))  # (6N, 6)
    C = mm_t(Z, Gam - _mt_m(J, Aa)) - mm_t(Aa, Y)  # (6N, n): dF/2 = <dJ, C> + <Aa, dG^T>
    Cc = np.zeros((6, n))  # point form -> spatial form, column j of the arm j belongs to
    Cs = np.zeros((6, n))
    for e in range(N):
        Ch = _mt_m(T6[e], C[6 * e : 6 * e + 6])
        Cs += Ch
        for j in range(n):
            if chi[e, j] != 0.0:
                Cc[:, j] += Ch[:, j]
    Lam = _cho_solve(LI, Cs)
    f = _joint_partials(Cc, Xi, H, Lam, mm_t(Lam, K), S, arm_of)
    hh = np.zeros((N, 6))  # the end-effector point moves; G moves with the target
    for e in range(N):
        q = _vee(mm_t(C[6 * e : 6 * e + 3], Js[e, 3:]))
        hh[e, :3] = q
        hh[e, 3:] = cross3(pe[e], q)
    for i in range(N):  # (arm 0's joints move the target)
        hh[0, 3:] += cross3(r[i], _vee(Aa[6 * i : 6 * i + 3, 3:]))
    g_th = np.empty(n)
    for k in range(n):
        t = 0.0
        e = arm_of[k]
        for c in range(6):
            t += Xi[k, c] * (f[k, c] - hh[e, c])
        g_th[k] = scale * t
    return m, g_xb, g_th, True
