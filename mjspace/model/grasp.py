"""Grasp matrix and end-effector poses implied by a target pose (the paper's Eqs. 6 and 18).

G (6 x 6N) maps end-effector wrenches to the target wrench; G^T maps the target twist
xdot_t = [v_t; w_t] (inertial frame) to the end-effector twists: v_ei = v_t + w_t x r_i,
w_ei = w_t, with r_i = p_ei - p_t the grasp point relative to the target centre,
inertial frame.

Where the chain is open (at a perturbed joint vector, or with a stretched weld), r_i is
taken from the target pose and the grasp frames, r_i = R_t tp_ei: G depends on the target
pose alone, and the target pose is the one implied by end effector 0 (kinematics.py).
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from .lie import skew, so3_log

__all__ = ["grasp_matrix", "grasp_points", "desired_ee_poses", "ee_pose_error"]


def grasp_points(target_R: np.ndarray, grasp: np.ndarray) -> np.ndarray:
    """r_i = R_t tp_ei [m], (B, N, 3) for target_R (B, 3, 3) and grasp frames (N, 4, 4)."""
    return np.einsum("bij,nj->bni", target_R, grasp[:, :3, 3])


def grasp_matrix(r: np.ndarray) -> np.ndarray:
    """G (B, 6, 6N) from grasp points r (B, N, 3): blocks [[I, 0], [[r_i]x, I]]."""
    B, N = r.shape[:2]
    G = np.zeros((B, N, 6, 6))
    G[..., :3, :3] = np.eye(3)
    G[..., 3:, 3:] = np.eye(3)
    G[..., 3:, :3] = skew(r)
    return np.concatenate(list(np.moveaxis(G, 1, 0)), axis=-1)


def desired_ee_poses(
    target_p: npt.ArrayLike, target_R: npt.ArrayLike, grasp: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """End-effector poses for a target pose: T_ei = T_t tTe_i. Returns p (..., N, 3), R (..., N, 3, 3)."""
    target_p = np.asarray(target_p, dtype=float)
    target_R = np.asarray(target_R, dtype=float)
    R = target_R[..., None, :, :] @ grasp[:, :3, :3]
    p = target_p[..., None, :] + np.einsum("...ij,nj->...ni", target_R, grasp[:, :3, 3])
    return p, R


def ee_pose_error(p_des: np.ndarray, R_des: np.ndarray, p: np.ndarray, R: np.ndarray) -> np.ndarray:
    """Pose error (..., 6) = [p_des - p; log(R_des R^T)] of frames p (..., 3), R (..., 3, 3)
    against p_des, R_des (broadcast), batched over leading axes.

    Position error [m] and rotation-vector error [rad], inertial frame, so that the
    feedback term Lambda e of Eq. 17 is an end-effector twist that reduces the error. The
    controller's online path computes the same formula in ChainEvaluator.pose_error.
    """
    p_des, p = np.asarray(p_des, float), np.asarray(p, float)
    e = np.empty(np.broadcast_shapes(p_des.shape, p.shape)[:-1] + (6,))
    e[..., :3] = p_des - p
    e[..., 3:] = so3_log(np.asarray(R_des, float) @ np.swapaxes(R, -1, -2))
    return e
