"""Manipulability m^w (Eq. 12) and task compatibility m^s (Eq. 15), and their gradients.

With A = W J^+ G^T (n x 6) the target-velocity ellipsoid is xdot_t^T (A^T A) xdot_t <= 1
(Eqs. 11, 12, 14, 15 as printed need their first J^+ transposed to give this), so with
M = A^T A:
    m^w = det(M)^(-1/2),        m^s = (u^T M u)^(-1/2),   |u| = 1, u in the inertial frame.
W = diag(1 / thetadot_max) [s/rad]; m^w has units of the product of the ellipsoid's
semi-axes (m/s)^3 (rad/s)^3, m^s those of the direction u.

The index is a function of x = (r_b, R_b, theta). Where theta opens the closed chain the
target pose is the one implied by end effector 0 (see grasp.py), consistently.

Gradients are returned in twist coordinates: dm/dx_b = [dm/dr_b, dm/dw_b] (6,) with w_b
an inertial-frame rotation R_b <- exp(delta [w]x) R_b, and dm/dtheta (n,). Three routes:
:func:`reference_gradient`, the paper's 42 sequential quaternion central differences (the
controllers' ``gradient = "reference"``); :meth:`ManipulabilityModel.gradient`, the same
central differences batched into one pass on SO(3); and :meth:`ChainEvaluator.gradient`,
the exact analytic gradient of the online path (``gradient = "fast"``, the default;
evaluator.py), which also computes every other task term once per step.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from .grasp import grasp_matrix, grasp_points
from .kinematics import ChainModel
from .lie import quat_rate_matrix, quat_to_mat, so3_exp
from .momentum import MomentumModel, generalized_jacobian

__all__ = ["ManipulabilityModel", "manipulability_matrix", "index_w", "index_s", "reference_gradient", "DEFAULT_STEP"]

DEFAULT_STEP = 1e-6  # central-difference step [rad] or [m]; error budget in tests/model/test_model_properties.py


def manipulability_matrix(J: np.ndarray, G: np.ndarray, w_diag: np.ndarray) -> np.ndarray:
    """M = A^T A with A = W J^+ G^T, batched: J (B, 6N, n), G (B, 6, 6N) -> (B, 6, 6)."""
    # J^+ G^T = J^T (J J^T)^-1 G^T: one solve instead of an SVD-based pinv.
    JJt = J @ np.swapaxes(J, -1, -2)
    X = np.linalg.solve(JJt, np.swapaxes(G, -1, -2))  # (B, 6N, 6)
    A = w_diag[None, :, None] * (np.swapaxes(J, -1, -2) @ X)  # (B, n, 6)
    return np.swapaxes(A, -1, -2) @ A


def index_w(M: np.ndarray) -> np.ndarray:
    """m^w = det(M)^(-1/2), batched."""
    sign, logdet = np.linalg.slogdet(M)
    return np.where(sign > 0, np.exp(-0.5 * logdet), 0.0)


def index_s(M: np.ndarray, u: np.ndarray) -> np.ndarray:
    """m^s = (u^T M u)^(-1/2), batched; u (6,) unit."""
    return 1.0 / np.sqrt(np.einsum("i,bij,j->b", u, M, u))


class ManipulabilityModel:
    """Evaluates m^w or m^s and its gradient at batches of configurations."""

    def __init__(self, chain: ChainModel, momentum: MomentumModel, rate_limit: np.ndarray):
        self.chain = chain
        self.momentum = momentum
        rate_limit = np.broadcast_to(np.asarray(rate_limit, dtype=float), (chain.n,))
        self.w_diag = 1.0 / rate_limit

    def matrix(self, base_p: npt.ArrayLike, base_R: npt.ArrayLike, theta: npt.ArrayLike) -> np.ndarray:
        """M (B, 6, 6) at a batch of configurations."""
        kin = self.chain.fk(np.asarray(base_p, float), np.asarray(base_R, float), np.asarray(theta, float))
        Jb, Jm = self.chain.jacobians(kin)
        mm = self.momentum.matrices(kin)
        J = generalized_jacobian(Jb, Jm, mm)
        G = grasp_matrix(grasp_points(kin.target_R, self.chain.grasp))
        return manipulability_matrix(J, G, self.w_diag)

    def evaluate(
        self,
        base_p: npt.ArrayLike,
        base_R: npt.ArrayLike,
        theta: npt.ArrayLike,
        index: str = "mw",
        u: np.ndarray | None = None,
    ) -> np.ndarray:
        """The index (B,) at a batch of configurations."""
        M = self.matrix(base_p, base_R, theta)
        if index == "mw":
            return index_w(M)
        assert u is not None, "m^s needs a direction u"
        return index_s(M, u)

    def gradient(
        self,
        base_p: npt.ArrayLike,
        base_R: npt.ArrayLike,
        theta: npt.ArrayLike,
        index: str = "mw",
        u: np.ndarray | None = None,
        step: float = DEFAULT_STEP,
    ) -> tuple[float, np.ndarray, np.ndarray]:
        """(m, dm/dx_b (6,), dm/dtheta (n,)) by central differences in ONE batched pass.

        Only coordinates the index depends on are perturbed: translation of the whole
        system changes nothing, so dm/dr_b = 0 for both indices; a rigid rotation leaves
        det M unchanged, so dm/dw_b = 0 for m^w (M -> E M E^T with det E = 1). For m^s the base rotation is
        perturbed on SO(3).
        """
        base_p = np.asarray(base_p, float)
        base_R = np.asarray(base_R, float)
        theta = np.asarray(theta, float)
        n = theta.shape[0]
        n_rot = 3 if index == "ms" else 0
        k = n + n_rot
        B = 1 + 2 * k
        th = np.broadcast_to(theta, (B, n)).copy()
        Rb = np.broadcast_to(base_R, (B, 3, 3)).copy()
        eye = np.eye(n)
        th[1 : 1 + n] += step * eye
        th[1 + k : 1 + k + n] -= step * eye
        if n_rot:
            E = so3_exp(step * np.eye(3))
            Et = np.swapaxes(E, -1, -2)
            Rb[1 + n : 1 + k] = E @ base_R
            Rb[1 + k + n :] = Et @ base_R
        pb = np.broadcast_to(base_p, (B, 3))
        m = self.evaluate(pb, Rb, th, index, u)
        diff = (m[1 : 1 + k] - m[1 + k :]) / (2 * step)
        g_xb = np.zeros(6)
        g_xb[3:] = diff[n:] if n_rot else 0.0
        return float(m[0]), g_xb, diff[:n]


def reference_gradient(
    model: ManipulabilityModel,
    base_p: npt.ArrayLike,
    base_q: npt.ArrayLike,
    theta: npt.ArrayLike,
    index: str = "mw",
    u: np.ndarray | None = None,
    step: float = DEFAULT_STEP,
) -> tuple[float, np.ndarray, np.ndarray]:
    """The paper's Eq. 23: 42 sequential central differences over (r_b, q_b, theta).

    Quaternion components are perturbed one at a time (leaving the unit sphere; m is
    evaluated at q/|q|) and mapped to an inertial angular velocity by
    dm/dw = 1/2 dm/dq Q(q). Kept as the reference the fast path is tested and
    benchmarked against. Returns (m, dm/dx_b (6,), dm/dtheta (n,)).
    """
    base_p = np.asarray(base_p, float)
    base_q = np.asarray(base_q, float)
    theta = np.asarray(theta, float)

    def m_at(p, q, th):
        R = quat_to_mat(q / np.linalg.norm(q))
        return float(model.evaluate(p[None], R[None], th[None], index, u)[0])

    m0 = m_at(base_p, base_q, theta)
    g_r = np.zeros(3)
    for i in range(3):
        e = np.zeros(3)
        e[i] = step
        g_r[i] = (m_at(base_p + e, base_q, theta) - m_at(base_p - e, base_q, theta)) / (2 * step)
    g_q = np.zeros(4)
    for i in range(4):
        e = np.zeros(4)
        e[i] = step
        g_q[i] = (m_at(base_p, base_q + e, theta) - m_at(base_p, base_q - e, theta)) / (2 * step)
    g_t = np.zeros(theta.shape[0])
    for i in range(theta.shape[0]):
        e = np.zeros(theta.shape[0])
        e[i] = step
        g_t[i] = (m_at(base_p, base_q, theta + e) - m_at(base_p, base_q, theta - e)) / (2 * step)
    g_w = 0.5 * g_q @ quat_rate_matrix(base_q)
    return m0, np.concatenate([g_r, g_w]), g_t
