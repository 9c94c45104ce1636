"""The online path: the closed-chain model at one configuration, fast, with the exact gradient
of the manipulability indices (:class:`ChainEvaluator`), as the controllers evaluate it each step.

Same functions as ChainModel / MomentumModel / ManipulabilityModel (the batched reference
implementation in kinematics.py, momentum.py, manipulability.py), computed in spatial-vector
form; they agree to round-off (tests).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import numpy.typing as npt
from scipy.linalg import lapack

from .kinematics import ChainModel
from .manipulability import index_w
from .momentum import MomentumModel

__all__ = ["ChainEvaluator", "ChainState", "rotation_vectors"]

# ============================================================================ the online path
# One configuration at a time, in spatial-vector form, with the exact gradient. Every
# array op here was counted: numpy's per-call overhead (~1-2 us) dominates on arrays this
# small, so constant maps are precomputed and the work is a few dozen large-ish ops.
#
# Spatial vectors (origin-referenced, inertial frame): a twist is xi = (v_o; w), v_o the
# velocity of the point at the origin; a momentum is h = (P; L_o). A body's spatial
# inertia about the origin is S = [[m I, -[h]x], [[h]x, Ibar]] with h = m c and
# Ibar = I_c - m [c]x^2. Joint j's unit twist is xi_j = (p_j x z_j; z_j). With zero total
# momentum the base twist is -S_tot^-1 sum_j S_j xi_j thetadot_j, S_j the composite inertia
# of everything distal of joint j (the target belongs to arm 0's chain), so the generalized
# Jacobian of end effector e, in spatial form, is Js[e, j] = [j in arm e] xi_j - K_j with
# K = S_tot^-1 [S_j xi_j]; its point form at p_e is J[e] = T(p_e) Js[e], T(p) = [[I, -[p]x], [0, I]].
# This is J_m - J_b H_bc^-1 H_mc of momentum.py, to round-off.
#
# Exact gradient. F = <Phi, M> (m^s: Phi = u u^T, F = u^T M u; m^w: Phi = M^-1 and dF = d log det M).
# With Y = J^+ G^T, M = Y^T W^2 Y, Gam = W^2 Y Phi, Z = (J J^T)^-1 G^T, Aa = (J J^T)^-1 J Gam:
#     dF = 2 <dJ, C> + 2 <Aa, dG^T>,    C = Z (Gam - J^T Aa)^T - Aa Y^T
# (d J^+ = -J^+ dJ J^+ + (I - J^+ J) dJ^T (J J^T)^-1 for full row rank). A joint k moves its
# distal bodies by the twist xi_k, so every distal twist changes by ad(xi_k) xi_j, every
# distal inertia by -(ad^T S + S ad), momenta by -ad^T h; contracting those with C in
# reverse (adjoint) order gives all n partials from a handful of (6, 6, n) products. The
# base rotation partial follows from invariance: rotating the whole system by
# exp(d [e]x) maps M to E M E^T, so dm^s/dw_b = s^-3/2 sum_blocks u_b x (M u)_b, dm^w/dw_b = 0,
# dm/dr_b = 0. Matches the paper's central differences to their own error (tests/model/test_gradient.py).

_dpotrf = lapack.dpotrf
_dpotrs = lapack.dpotrs
_dsyevr = lapack.dsyevr


def _skew_map() -> np.ndarray:
    """(3, 9): skew(v).ravel() == v @ _SK."""
    S = np.zeros((3, 3, 3))
    S[0, 2, 1], S[0, 1, 2] = 1.0, -1.0
    S[1, 0, 2], S[1, 2, 0] = 1.0, -1.0
    S[2, 1, 0], S[2, 0, 1] = 1.0, -1.0
    return S.reshape(3, 9)


_SK = _skew_map()
_VEE = _SK.T.copy()  # (9, 3): <[x]x, Q> = x . (Q.ravel() @ _VEE)


def _t6_map() -> tuple[np.ndarray, np.ndarray]:
    """T(p) = [[I, -[p]x], [0, I]] flattened: T(p).ravel() == _T6_0 + p @ _T6_P."""
    T0 = np.eye(6).ravel()
    TP = np.zeros((3, 6, 6))
    TP[:, :3, 3:] = -_SK.reshape(3, 3, 3)
    return T0, TP.reshape(3, 36)


_T6_0, _T6_P = _t6_map()


def _ad_map() -> np.ndarray:
    """(6, 36): ad(xi).ravel() == xi @ _AD, ad(v; w) = [[[w]x, [v]x], [0, [w]x]] (xi1 x xi2 = ad(xi1) xi2)."""
    A = np.zeros((6, 6, 6))
    sk = _SK.reshape(3, 3, 3)
    A[:3, :3, 3:] = sk
    A[3:, :3, :3] = sk
    A[3:, 3:, 3:] = sk
    return A.reshape(6, 36)


_AD = _ad_map()
_AD_T = _AD.T.copy()  # (36, 6): <ad(xi), Q> = xi . (Q.ravel() @ _AD_T)


def _inertia_map() -> np.ndarray:
    """(16, 36): a body's pseudo-inertia E = int [x; 1][x; 1]^T dm (inertial frame, about the origin)
    -> its spatial inertia about the origin, flattened. With Sigma = E[:3, :3], h = E[:3, 3],
    m = E[3, 3]: S = [[m I, -[h]x], [[h]x, tr(Sigma) I - Sigma]]. E transforms as T E T^T and
    adds over bodies, so composites are sums of E."""
    L = np.zeros((4, 4, 6, 6))
    L[3, 3, :3, :3] = np.eye(3)
    sk = _SK.reshape(3, 3, 3)
    L[:3, 3, :3, 3:] = -sk
    L[:3, 3, 3:, :3] = sk
    for a in range(3):
        for b in range(3):
            L[a, b, 3 + a, 3 + b] -= 1.0
        L[a, a, 3:, 3:] += np.eye(3)
    return L.reshape(16, 36)


_INERTIA = _inertia_map()
_DIAG6 = (np.arange(6), np.arange(6))


def rotation_vectors(R: np.ndarray) -> np.ndarray:
    """lie.so3_log for a short stack (N, 3, 3) of rotations, in plain Python floats.

    The same route (Shepperd's quaternion, largest component first, w >= 0, then
    2 atan2(|v|, w) v / |v|), without the numpy overhead that dominates for N = 2.
    """
    return np.array(_rotation_vector_rows(np.asarray(R, dtype=float).reshape(-1, 3, 3).tolist()))


def _rotation_vector_rows(R: list) -> list[tuple[float, float, float]]:
    """rotation_vectors of the rotations R (a list of 3 x 3 nested lists, ndarray.tolist()'s) as a list of
    (x, y, z) rows [rad] (for a caller that writes them into an array)."""
    out = []
    for (a00, a01, a02), (a10, a11, a12), (a20, a21, a22) in R:
        tr = a00 + a11 + a22
        if tr >= a00 and tr >= a11 and tr >= a22:  # the scalar part is the largest (small rotations)
            r = math.sqrt(max(1.0 + tr, 1e-300))
            t = 2.0 * r
            w, x, y, z = 0.5 * r, (a21 - a12) / t, (a02 - a20) / t, (a10 - a01) / t
        else:
            cand = (1.0 + tr, 1.0 + 2.0 * a00 - tr, 1.0 + 2.0 * a11 - tr, 1.0 + 2.0 * a22 - tr)
            i = max(range(4), key=cand.__getitem__)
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
        out.append((k * x, k * y, k * z))
    return out


class ChainState:
    """Everything the online path computes at one configuration (inertial frame).

    Filled by :meth:`ChainEvaluator.state`; the manipulability pieces (JJt, L, Z, Y, M) by
    :meth:`ChainEvaluator.manipulability`. Attributes (n joints, N end effectors):
        frames (N, ns, 4, 4): per arm [base, joint frames 1..nj (a shorter arm padded with its last),
            end effector (only when an arm has a tool frame), target implied by that arm]
        ee_p (N, 3), ee_R (N, 3, 3), target_p (3,), target_R (3, 3) (implied by end effector 0)
        S (n + 1, 6, 6): composite spatial inertias (row n: the whole system)
        Xi (n, 6) joint twists, H (n, 6) momentum per unit joint rate (= H_mc^T about the origin)
        K (6, n) = S_tot^-1 H^T (the base twist is -K thetadot), Js (N, 6, n) spatial Jacobian
        J (6N, n) generalized Jacobian (point form), GT (6N, 6) = G^T at the state's target
    """

    __slots__ = (
        "base_p",
        "base_R",
        "frames",
        "ee_p",
        "ee_R",
        "target_p",
        "target_R",
        "S",
        "Xi",
        "H",
        "LI",
        "K",
        "Js",
        "T6",
        "Te",
        "J",
        "r",
        "GT",
        "JJt",
        "L",
        "Z",
        "Y",
        "M",
        "Jm",
    )

    base_p: np.ndarray
    base_R: np.ndarray
    frames: np.ndarray
    ee_p: np.ndarray
    ee_R: np.ndarray
    target_p: np.ndarray
    target_R: np.ndarray
    S: np.ndarray
    Xi: np.ndarray
    H: np.ndarray
    LI: np.ndarray
    K: np.ndarray
    Js: np.ndarray
    T6: np.ndarray
    Te: np.ndarray
    J: np.ndarray
    r: np.ndarray
    GT: np.ndarray
    JJt: Any  # None until filled on demand
    L: Any  # None until filled on demand
    Z: Any  # None until filled on demand
    Y: Any  # None until filled on demand
    M: Any  # None until filled on demand
    Jm: Any  # None until filled on demand

    def __init__(self) -> None:
        self.JJt = self.L = self.Z = self.Y = self.M = self.Jm = None


class ChainEvaluator:
    """The closed-chain model at one configuration, fast: J, G, M, m^w, m^s and their exact gradient.

    Same functions as ChainModel/MomentumModel/ManipulabilityModel (the batched reference
    implementation), computed in spatial-vector form; they agree to round-off (tests).
    """

    def __init__(self, chain: ChainModel, momentum: MomentumModel, rate_limit: np.ndarray):
        self.chain, self.momentum = chain, momentum
        N, nj, n = chain.n_arms, chain.nj, chain.n
        self.N, self.nj, self.n = N, nj, n
        has_tool = chain.tool is not None
        ns = nj + 2 + has_tool  # slots per arm: base, nj joints (padded), [tool], implied target
        self.ns = ns
        real = chain.real
        Rc, pc, d = chain.Rc[real], chain.pc[real], chain.d[real]  # (n, 3, 3), (n, 3), (n,)
        # Local transform [Rc, pc] RotZ(theta + offset) TransZ(d) = K0 + cos K1 + sin K2
        # (for a modified-DH row: RotX(alpha) TransX(a) RotZ(theta + offset) TransZ(d)).
        K = np.zeros((N, ns - 1, 3, 4, 4))
        K[:, :, 0] = np.eye(4)  # padded joints and the fixed slots start as the identity
        Kj = np.zeros((n, 3, 4, 4))
        Kj[:, 0, :3, 2] = Rc[:, :, 2]
        Kj[:, 0, :3, 3] = pc + Rc[:, :, 2] * d[:, None]
        Kj[:, 0, 3, 3] = 1.0
        Kj[:, 1, :3, 0], Kj[:, 1, :3, 1] = Rc[:, :, 0], Rc[:, :, 1]
        Kj[:, 2, :3, 0], Kj[:, 2, :3, 1] = Rc[:, :, 1], -Rc[:, :, 0]
        K[:, :nj][real] = Kj
        if has_tool:
            K[:, nj, 0] = chain.tool  # T_e = T_last tool
        K[:, ns - 2, 0] = chain.grasp_inv  # last slot: T_e tTe^-1, the target implied by that arm
        self._Kmat = K.reshape(N * (ns - 1), 3, 16)
        self._coef = np.zeros((N * (ns - 1), 1, 3))
        self._coef[:, 0, 0] = 1.0
        self._jslot = (np.arange(N)[:, None] * (ns - 1) + np.arange(nj)[None])[real]
        self._offset = chain.offset[real].copy()
        self._X = np.zeros((N, ns, 4, 4))
        self._X[:, 0, 3, 3] = 1.0
        self._grasp_p = chain.grasp[:, :3, 3].copy()  # (N, 3) grasp points in the target frame
        self._grasp_R = chain.grasp[:, :3, :3].copy()
        # Bodies in momentum.py's order: base, links arm by arm, target (if included).
        mom = momentum
        nb = len(mom.mass)
        slot = [0] + [e * ns + 1 + j for e in range(N) for j in range(chain.arm_joints[e])]
        if mom.include_target:
            slot.append(ns - 1)  # arm 0's implied target
        self._body_slot = np.array(slot)
        # Pseudo-inertia of every body in its own frame: [[Sigma_c + m c c^T, m c], [m c^T, m]],
        # Sigma_c = tr(I_c)/2 I - I_c the second moment about the centre of mass.
        E = np.zeros((nb, 4, 4))
        for i in range(nb):
            m, c, Ic = mom.mass[i], mom.com_local[i], mom.inertia[i]
            E[i, :3, :3] = 0.5 * np.trace(Ic) * np.eye(3) - Ic + m * np.outer(c, c)
            E[i, :3, 3] = E[i, 3, :3] = m * c
            E[i, 3, 3] = m
        self._E = E
        D = np.zeros((n + 1, nb))
        D[:n] = mom.ancestors.T  # body i is distal of joint j
        D[n] = 1.0
        self._DL = D  # composites: D @ E
        self._link_slot = self._body_slot[1 : 1 + n]
        arm_of = np.repeat(np.arange(N), chain.arm_joints)
        self._arm_of = arm_of
        idx = np.arange(n)
        same = arm_of[:, None] == arm_of[None, :]
        self._Sge_T = (same & (idx[None, :] >= idx[:, None])).astype(float).T.copy()  # [j, k]: j >= k, same arm
        self._Slt_T = (same & (idx[None, :] < idx[:, None])).astype(float).T.copy()
        self._chi = (arm_of[None, :] == np.arange(N)[:, None]).astype(float)  # (N, n)
        self.set_rate_limit(rate_limit)

    def set_rate_limit(self, rate_limit: npt.ArrayLike) -> None:
        rate_limit = np.broadcast_to(np.asarray(rate_limit, dtype=float), (self.n,))
        self.w_diag = 1.0 / rate_limit
        self._w2 = self.w_diag**2

    # ------------------------------------------------------------------ nominal
    def kinematic_state(self, base_p: np.ndarray, base_R: np.ndarray, theta: np.ndarray) -> ChainState:
        """A state for what reads only its pose, frames, Xi, H and K (the controller's geometry at the
        states it looks ahead to): here the full state; the compiled evaluator computes those alone."""
        return self.state(base_p, base_R, theta)

    def state(self, base_p: np.ndarray, base_R: np.ndarray, theta: np.ndarray) -> ChainState:
        """Kinematics, composite inertias, the generalized Jacobian J and G^T at one configuration."""
        N, n, ns = self.N, self.n, self.ns
        st = ChainState()
        st.base_p, st.base_R = base_p, base_R
        th = theta + self._offset
        coef = self._coef
        coef[self._jslot, 0, 1] = np.cos(th)
        coef[self._jslot, 0, 2] = np.sin(th)
        X = self._X
        X[:, 1:] = (coef @ self._Kmat).reshape(N, ns - 1, 4, 4)
        X[:, 0, :3, :3] = base_R
        X[:, 0, :3, 3] = base_p
        off = 1
        while off < ns:  # prefix products (Hillis-Steele): frame k = base * local_1 * ... * local_k
            X[:, off:] = X[:, :-off] @ X[:, off:]
            off *= 2
        st.frames = X.copy()
        Xf = st.frames.reshape(N * ns, 4, 4)
        T = Xf[self._body_slot]  # (nb, 4, 4) body frames
        Ew = (T @ self._E @ np.swapaxes(T, 1, 2)).reshape(-1, 16)
        S = ((self._DL @ Ew) @ _INERTIA).reshape(n + 1, 6, 6)
        Tl = Xf[self._link_slot]
        z = Tl[:, :3, 2]
        p = Tl[:, :3, 3]
        Xi = np.empty((n, 6))
        Xi[:, :3] = ((p @ _SK).reshape(n, 3, 3) @ z[:, :, None])[:, :, 0]
        Xi[:, 3:] = z
        H = (S[:n] @ Xi[:, :, None])[:, :, 0]
        LI, info = _dpotrf(S[n], lower=1)
        if info:
            raise np.linalg.LinAlgError("system inertia is not positive definite")
        K = _dpotrs(LI, H.T, lower=1)[0]
        Js = self._chi[:, None, :] * Xi.T[None] - K[None]
        Te = st.frames[:, ns - 2]
        Tt = st.frames[0, ns - 1]
        pe = Te[:, :3, 3]
        r = self._grasp_p @ Tt[:3, :3].T  # grasp points relative to the target centre
        T6 = (_T6_0 + np.concatenate([pe, r]) @ _T6_P).reshape(2 * N, 6, 6)
        st.T6, st.Te = T6, T6[:N]
        st.J = (T6[:N] @ Js).reshape(6 * N, n)
        st.GT = T6[N:].reshape(6 * N, 6)
        st.ee_p, st.ee_R = pe, Te[:, :3, :3]
        st.target_p, st.target_R = Tt[:3, 3], Tt[:3, :3]
        st.S, st.Xi, st.H, st.LI, st.K, st.Js, st.r = S, Xi, H, LI, K, Js, r
        return st

    def joint_jacobian(self, st: ChainState) -> np.ndarray:
        """J_m (6N, n): end-effector twists per joint rate with the base held (point form)."""
        if st.Jm is None:
            st.Jm = (st.Te @ (self._chi[:, None, :] * st.Xi.T[None])).reshape(6 * self.N, self.n)
        return st.Jm

    def momentum_matrices(self, st: ChainState) -> tuple[np.ndarray, np.ndarray]:
        """H_bc (6, 6), H_mc (6, n) about the inertial origin, base twist [v_b at r_b; w_b] (momentum.py)."""
        Tb = (_T6_0 - np.asarray(st.base_p, float) @ _T6_P).reshape(6, 6)  # origin twist from [v_b; w_b]
        return st.S[self.n] @ Tb, st.H.T.copy()

    def grasp_transpose(self, target_R: np.ndarray) -> np.ndarray:
        """G^T (6N, 6) for a target attitude (grasp.grasp_matrix, transposed)."""
        return self.grasp_transpose_at(self.grasp_points(target_R))

    def grasp_points(self, target_R: np.ndarray) -> np.ndarray:
        """r_i (N, 3) [m]: the grasp points relative to the target centre at a target attitude (inertial frame)."""
        return self._grasp_p @ np.asarray(target_R).T

    def grasp_transpose_at(self, r: np.ndarray) -> np.ndarray:
        """G^T (6N, 6) for grasp points r (N, 3) [m]: its entries are 0, 1 and each of r's components (some
        negated) exactly, so two G^T are equal elementwise where, and only where, their finite r are."""
        return (_T6_0 + r @ _T6_P).reshape(6 * self.N, 6)

    def desired_ee(self, target_p: npt.ArrayLike, target_R: npt.ArrayLike) -> tuple[np.ndarray, np.ndarray]:
        """End-effector poses T_t tTe_i for a target pose: p (N, 3), R (N, 3, 3) (grasp.desired_ee_poses)."""
        target_R = np.asarray(target_R, float)
        return self.desired_ee_at(target_p, target_R, self.grasp_points(target_R))

    def desired_ee_at(self, target_p: npt.ArrayLike, R: np.ndarray, r: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """desired_ee at the target attitude R, its grasp points r = grasp_points(R) (N, 3) [m] at hand."""
        return target_p + r, R @ self._grasp_R

    def pose_error(self, st: ChainState, p_des: np.ndarray, R_des: np.ndarray) -> np.ndarray:
        """Stacked end-effector pose error (6N,): grasp.ee_pose_error's formula for the state's end
        effectors, with the small-stack rotation log (agrees with it to round-off, tests)."""
        e = np.empty((self.N, 6))
        np.subtract(p_des, st.ee_p, out=e[:, :3])
        e[:, 3:] = _rotation_vector_rows((R_des @ np.swapaxes(st.ee_R, 1, 2)).tolist())
        return e.reshape(-1)

    # ------------------------------------------------------------------ manipulability
    def manipulability(self, st: ChainState) -> np.ndarray:
        """M = A^T A (6, 6), A = W J^+ G^T at the state's own target (Eq. 11, transposed J^+)."""
        if st.M is None:
            J = st.J
            st.JJt = J @ J.T
            L, info = _dpotrf(st.JJt, lower=1)
            st.L = L if info == 0 else None
            st.Z = self._solve_jjt(st, st.GT)
            st.Y = J.T @ st.Z
            A = self.w_diag[:, None] * st.Y
            st.M = A.T @ A
        return st.M

    @staticmethod
    def _solve_jjt(st: ChainState, B: np.ndarray) -> np.ndarray:
        if st.L is not None:
            return _dpotrs(st.L, B, lower=1)[0]
        return np.linalg.solve(st.JJt, B)  # singular or indefinite J J^T: as manipulability_matrix does

    @staticmethod
    def index_w(M: np.ndarray) -> float:
        L, info = _dpotrf(M, lower=1)
        if info:
            return float(index_w(M[None])[0])
        return 1.0 / float(L[_DIAG6].prod())  # det(M)^-1/2 = 1 / prod diag(chol M)

    @staticmethod
    def index_s(M: np.ndarray, u: np.ndarray) -> float:
        return float(1.0 / np.sqrt(u @ M @ u))

    def sigma_min_sq(self, JJt: np.ndarray) -> float:
        """Smallest eigenvalue of J J^T (= sigma_min(J)^2), clipped at 0."""
        w = _dsyevr(JJt, compute_v=0, range="I", il=1, iu=1)[0]
        return max(float(w[0]), 0.0)

    # ------------------------------------------------------------------ exact gradient
    def gradient(
        self, st: ChainState, index: str = "mw", u: np.ndarray | None = None
    ) -> tuple[float, np.ndarray, np.ndarray]:
        """(m, dm/dx_b (6,), dm/dtheta (n,)), exact; x_b = [r_b; w_b] with w_b an inertial rotation."""
        M = self.manipulability(st)
        n, N = self.n, self.N
        g_xb = np.zeros(6)
        J, Y, Z = st.J, st.Y, st.Z
        if index == "ms":
            assert u is not None, "m^s needs a direction u"
            Mu = M @ u
            s = float(u @ Mu)
            m = s**-0.5
            scale = -(s**-1.5)  # dm = -1/2 s^-3/2 dF, dF = 2 (...)
            a, b = u.tolist(), Mu.tolist()
            g_xb[3:] = (-scale) * np.array(
                [
                    a[1] * b[2] - a[2] * b[1] + a[4] * b[5] - a[5] * b[4],
                    a[2] * b[0] - a[0] * b[2] + a[5] * b[3] - a[3] * b[5],
                    a[0] * b[1] - a[1] * b[0] + a[3] * b[4] - a[4] * b[3],
                ]
            )
            Gam = (self._w2 * (Y @ u))[:, None] * u[None, :]  # W^2 Y u u^T
        else:
            LM, info = _dpotrf(M, lower=1)
            if info:
                return 0.0, g_xb, np.zeros(n)
            m = 1.0 / float(LM[_DIAG6].prod())
            scale = -m  # d log det M = dF; dm = -1/2 m dF
            Gam = _dpotrs(LM, (self._w2[:, None] * Y).T, lower=1)[0].T  # W^2 Y M^-1
        Aa = self._solve_jjt(st, J @ Gam)  # (6N, 6)
        C = Z @ (Gam - J.T @ Aa).T - Aa @ Y.T  # (6N, n): dF/2 = <dJ, C> + <Aa, dG^T>
        Cb = C.reshape(N, 6, n)
        # Point form -> spatial form: <T dJs, C> = <dJs, T^T C>
        Ch = np.swapaxes(st.Te, 1, 2) @ Cb  # (N, 6, n)
        Cc = (self._chi[:, None, :] * Ch).sum(axis=0)  # column j of the arm j belongs to
        Cs = Ch.sum(axis=0)
        Xi, H, K, S = st.Xi, st.H, st.K, st.S
        Lam = _dpotrs(st.LI, Cs, lower=1)[0]  # S_tot^-1 Cs (6, n)
        Psi = Lam @ K.T  # (6, 6)
        XiT = Xi.T
        # sum_j [j >= k] (Cc_j xi_j^T + H_j Lam_j^T) and sum_j [j < k] Lam_j xi_j^T, as (k, 6, 6)
        P1 = (Cc[:, None, :] * XiT[None] + H.T[:, None, :] * Lam[None]).reshape(36, n)
        P2 = (Lam[:, None, :] * XiT[None]).reshape(36, n)
        Q1 = (P1 @ self._Sge_T).T  # (k, 36)
        Phi_k = (Psi.reshape(1, 36) - (P2 @ self._Slt_T).T).reshape(n, 6, 6)
        Q = Q1 - (S[:n] @ (Phi_k + np.swapaxes(Phi_k, 1, 2))).reshape(n, 36)
        f = Q @ _AD_T  # (k, 6): <ad(xi_k), Q_k> = xi_k . f_k
        # Two more per-arm terms, both linear in xi_k:
        # - the end-effector point moves, -<[dp_e]x Js_w, C_v> with dp_e = v_k + z_k x p_e (k in arm e):
        #   -xi_k . (q_e, p_e x q_e), q_e = vee(C_v Js_w^T);
        # - G moves with the target (k in arm 0): <Aa, dG^T> = -z_k . sum_i r_i x vee(Aa_i[:3, 3:]).
        V = np.empty((2 * N, 9))
        V[:N] = (Cb[:, :3] @ np.swapaxes(st.Js[:, 3:], 1, 2)).reshape(N, 9)
        V[N:] = Aa.reshape(N, 6, 6)[:, :3, 3:].reshape(N, 9)
        qd = V @ _VEE  # (2N, 3): q_e, then vee(Aa_i)
        crs = -(st.T6[:, :3, 3:] @ qd[:, :, None])[:, :, 0]  # [p_e]x q_e, [r_i]x vee_i (T6 holds -[x]x)
        hh = np.empty((N, 6))
        hh[:, :3] = qd[:N]
        hh[:, 3:] = crs[:N]
        hh[0, 3:] += crs[N:].sum(axis=0)
        g_th = scale * np.einsum("ij,ij->i", Xi, f - hh[self._arm_of])
        return m, g_xb, g_th

    def rate_gradient(self, st: ChainState, index: str = "mw", u: np.ndarray | None = None) -> tuple[float, np.ndarray]:
        """(m, total rate gradient dm/dtheta - dm/dx_b H_bc^-1 H_mc (n,)) (Eq. 21), exact."""
        m, g_xb, g_th = self.gradient(st, index, u)
        # H_bc^-1 H_mc = -(base twist per joint rate); its angular rows are K's.
        return m, g_th - g_xb[3:] @ st.K[3:]
