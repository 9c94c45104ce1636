"""Forward kinematics and Jacobians of the free-floating multi-arm robot, batched, in numpy.

No MuJoCo call is made here: this is the analytical model that MuJoCo (the plant) is
checked against.

Conventions:
- Inertial frame: the world frame of the MJCF (zero gravity, no preferred axis).
- Base pose: position r_b [m] of the base centre of mass and rotation R_b (base -> inertial).
- Base twist xdot_b = [v_b; w_b], both INERTIAL-frame vectors [m/s, rad/s]. (MuJoCo's free
  joint stores w in the base frame; :mod:`mjspace.sim.plant` converts at the edge.)
- Joint vector theta: the arms stacked in the order of ``Robot.arms`` (left, then right).
- End-effector twists: 6 rows per end effector, linear velocity of the frame origin then
  angular velocity, inertial frame, end effectors stacked in arm order.
- Every function accepts a leading batch axis B (pass arrays of shape (B, ...)); the
  unbatched helpers in :class:`ChainModel` add and drop it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from ..robot.description import Robot
from .lie import invert_transform, skew

__all__ = ["ChainModel", "Kinematics"]


@dataclass
class Kinematics:
    """Result of forward kinematics for a batch of B configurations (all inertial frame).

    joint_p, joint_R: origin [m] and rotation of every link frame, (B, n, 3) and (B, n, 3, 3);
        joint j's axis is joint_R[..., j, :, 2] through joint_p[..., j, :].
    ee_p, ee_R: end-effector frames, (B, N, 3) and (B, N, 3, 3).
    target_p, target_R: target pose implied by end effector 0 and its grasp frame.
    base_p, base_R: the base pose that was given.
    """

    base_p: np.ndarray
    base_R: np.ndarray
    joint_p: np.ndarray
    joint_R: np.ndarray
    ee_p: np.ndarray
    ee_R: np.ndarray
    target_p: np.ndarray
    target_R: np.ndarray


class ChainModel:
    """Analytical model of a Robot: FK, Jacobians (this module) and momentum (momentum.py).

    Precomputes the constant parts of every DH transform so that a batched FK call is a
    short loop over the joints of the longest arm, vectorised over arms and batch.
    """

    def __init__(self, robot: Robot):
        self.robot = robot
        self.n = robot.n_joints
        self.n_arms = len(robot.arms)
        self.slices = robot.joint_slices
        lengths = {a.n_joints for a in robot.arms}
        if len(lengths) != 1:
            raise ValueError("ChainModel vectorises over arms and needs arms of equal length")
        self.nj = lengths.pop()
        # (N, nj) tables of the DH rows.
        self.alpha = np.array([[r.alpha for r in a.dh] for a in robot.arms])
        self.a = np.array([[r.a for r in a.dh] for a in robot.arms])
        self.d = np.array([[r.d for r in a.dh] for a in robot.arms])
        self.offset = np.array([[r.offset for r in a.dh] for a in robot.arms])
        ca, sa = np.cos(self.alpha), np.sin(self.alpha)
        Rx = np.zeros((self.n_arms, self.nj, 3, 3))
        Rx[..., 0, 0] = 1.0
        Rx[..., 1, 1], Rx[..., 1, 2] = ca, -sa
        Rx[..., 2, 1], Rx[..., 2, 2] = sa, ca
        self.Rx = Rx
        self.grasp = np.stack([a.grasp for a in robot.arms])  # (N, 4, 4) tTe
        self.grasp_inv = np.stack([invert_transform(g) for g in self.grasp])

    # ------------------------------------------------------------------ kinematics
    def fk(self, base_p: np.ndarray, base_R: np.ndarray, theta: np.ndarray) -> Kinematics:
        """Forward kinematics for base pose (B,3), (B,3,3) and joints (B,n) [m, rad]."""
        base_p = np.asarray(base_p, dtype=float)
        base_R = np.asarray(base_R, dtype=float)
        theta = np.asarray(theta, dtype=float)
        B = theta.shape[0]
        N, nj = self.n_arms, self.nj
        th = theta.reshape(B, N, nj) + self.offset
        c, s = np.cos(th), np.sin(th)
        Rz = np.zeros((B, N, nj, 3, 3))
        Rz[..., 0, 0], Rz[..., 0, 1] = c, -s
        Rz[..., 1, 0], Rz[..., 1, 1] = s, c
        Rz[..., 2, 2] = 1.0
        Rloc = self.Rx[None] @ Rz  # (B, N, nj, 3, 3): RotX(alpha) RotZ(theta + offset)
        Rs = np.empty((B, N, nj, 3, 3))
        ps = np.empty((B, N, nj, 3))
        R = np.broadcast_to(base_R[:, None], (B, N, 3, 3))
        p = np.broadcast_to(base_p[:, None], (B, N, 3))
        for j in range(nj):
            # p_j = p_{j-1} + R_{j-1} (a, 0, 0) + R_j (0, 0, d)
            p = p + R[..., :, 0] * self.a[None, :, j, None]
            R = R @ Rloc[:, :, j]
            p = p + R[..., :, 2] * self.d[None, :, j, None]
            Rs[:, :, j] = R
            ps[:, :, j] = p
        ee_R, ee_p = Rs[:, :, -1], ps[:, :, -1]
        # Target pose implied by end effector 0: T_t = T_e0 tTe0^-1.
        gi = self.grasp_inv[0]
        target_R = ee_R[:, 0] @ gi[:3, :3]
        target_p = ee_p[:, 0] + ee_R[:, 0] @ gi[:3, 3]
        return Kinematics(
            base_p=base_p,
            base_R=base_R,
            joint_p=ps.reshape(B, N * nj, 3),
            joint_R=Rs.reshape(B, N * nj, 3, 3),
            ee_p=ee_p,
            ee_R=ee_R,
            target_p=target_p,
            target_R=target_R,
        )

    def fk1(self, base_p: npt.ArrayLike, base_R: npt.ArrayLike, theta: npt.ArrayLike) -> Kinematics:
        """Unbatched convenience wrapper: fk for one configuration (arrays keep B = 1)."""
        return self.fk(np.asarray(base_p)[None], np.asarray(base_R)[None], np.asarray(theta)[None])

    # ------------------------------------------------------------------ Jacobians
    def jacobians(self, kin: Kinematics) -> tuple[np.ndarray, np.ndarray]:
        """End-effector Jacobians J_b (B, 6N, 6) and J_m (B, 6N, n) (inertial frame).

        xdot_e = J_b xdot_b + J_m thetadot with xdot_b = [v_b; w_b], w_b inertial.
        """
        B = kin.joint_p.shape[0]
        N, nj = self.n_arms, self.nj
        z = kin.joint_R[..., :, 2].reshape(B, N, nj, 3)
        pj = kin.joint_p.reshape(B, N, nj, 3)
        pe = kin.ee_p[:, :, None, :]
        Jm = np.zeros((B, N, 6, N, nj))
        lin = np.cross(z, pe - pj)  # (B, N, nj, 3)
        for k in range(N):
            Jm[:, k, :3, k, :] = np.swapaxes(lin[:, k], -1, -2)
            Jm[:, k, 3:, k, :] = np.swapaxes(z[:, k], -1, -2)
        Jb = np.zeros((B, N, 6, 6))
        Jb[..., :3, :3] = np.eye(3)
        Jb[..., 3:, 3:] = np.eye(3)
        Jb[..., :3, 3:] = -skew(kin.ee_p - kin.base_p[:, None, :])
        return Jb.reshape(B, 6 * N, 6), Jm.reshape(B, 6 * N, N * nj)
