"""Forward kinematics and Jacobians of the free-floating multi-arm robot, batched, in numpy.

No MuJoCo call is made here: this is the analytical model that MuJoCo (the plant) is
checked against.

Conventions:
- Inertial frame: the world frame of the MJCF (zero gravity, no preferred axis).
- Base pose: position r_b [m] of the base centre of mass and rotation R_b (base -> inertial).
- Base twist xdot_b = [v_b; w_b], both INERTIAL-frame vectors [m/s, rad/s]. (MuJoCo's free
  joint stores w in the base frame; :mod:`mjspace.sim.plant` converts at the edge.)
- Joint vector theta: the arms stacked in the order of ``RobotDescription.arms``.
- End-effector twists: 6 rows per end effector, linear velocity of the frame origin then
  angular velocity, inertial frame, end effectors stacked in arm order.
- Every function accepts a leading batch axis B (pass arrays of shape (B, ...)); the
  unbatched helpers in :class:`ChainModel` add and drop it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from ..robot.schema import RobotDescription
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

    Precomputes the constant parts of every joint transform (description.py) so that a
    batched FK call is a short loop over the joints of the longest arm, vectorised over
    arms and batch.
    """

    def __init__(self, robot: RobotDescription):
        self.robot = robot
        self.n = robot.n_joints
        self.n_arms = len(robot.arms)
        self.slices = robot.joint_slices
        self.arm_joints = [a.n_joints for a in robot.arms]
        # Arms of different lengths share one (N, nj) table: a shorter arm is padded at its tip
        # with fixed identity joints (rotation I, no translation, angle held at 0), which leave
        # its frames unchanged exactly; `real` marks the true joints.
        self.nj = nj = max(self.arm_joints)
        N = self.n_arms
        self.real = np.zeros((N, nj), dtype=bool)
        for k, m in enumerate(self.arm_joints):
            self.real[k, :m] = True
        self.Rc = np.broadcast_to(np.eye(3), (N, nj, 3, 3)).copy()  # joint rotations [rotation_j]
        self.pc = np.zeros((N, nj, 3))  # joint translations [m]
        self.d = np.zeros((N, nj))  # [m]
        self.offset = np.zeros((N, nj))  # [rad]
        for k, arm in enumerate(robot.arms):
            for j, jt in enumerate(arm.joints):
                self.Rc[k, j], self.pc[k, j] = jt.rotation, jt.translation
                self.d[k, j], self.offset[k, j] = jt.d, jt.offset
        # Only the translation components that are not exactly zero are added (for a DH arm:
        # the x component alone), so that the modified-DH special case costs what it did.
        self._pc_axes = [i for i in range(3) if np.any(self.pc[..., i] != 0.0)]
        self.tool = None
        if any(a.tool is not None for a in robot.arms):
            self.tool = np.stack([np.eye(4) if a.tool is None else np.asarray(a.tool, float) for a in robot.arms])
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
        if self.real.all():
            th = theta.reshape(B, N, nj) + self.offset
        else:
            th = np.zeros((B, N, nj))
            th[:, self.real] = theta
            th = th + self.offset
        c, s = np.cos(th), np.sin(th)
        Rz = np.zeros((B, N, nj, 3, 3))
        Rz[..., 0, 0], Rz[..., 0, 1] = c, -s
        Rz[..., 1, 0], Rz[..., 1, 1] = s, c
        Rz[..., 2, 2] = 1.0
        Rloc = self.Rc[None] @ Rz  # (B, N, nj, 3, 3): rotation_j RotZ(theta + offset)
        Rs = np.empty((B, N, nj, 3, 3))
        ps = np.empty((B, N, nj, 3))
        R = np.broadcast_to(base_R[:, None], (B, N, 3, 3))
        p = np.broadcast_to(base_p[:, None], (B, N, 3))
        for j in range(nj):
            # p_j = p_{j-1} + R_{j-1} translation_j + R_j (0, 0, d_j)
            for i in self._pc_axes:
                p = p + R[..., :, i] * self.pc[None, :, j, i, None]
            R = R @ Rloc[:, :, j]
            p = p + R[..., :, 2] * self.d[None, :, j, None]
            Rs[:, :, j] = R
            ps[:, :, j] = p
        ee_R, ee_p = Rs[:, :, -1], ps[:, :, -1]
        if self.tool is not None:  # end effector = last joint frame x tool
            ee_p = ee_p + np.einsum("bkij,kj->bki", ee_R, self.tool[:, :3, 3])
            ee_R = ee_R @ self.tool[None, :, :3, :3]
        # Target pose implied by end effector 0: T_t = T_e0 tTe0^-1.
        gi = self.grasp_inv[0]
        target_R = ee_R[:, 0] @ gi[:3, :3]
        target_p = ee_p[:, 0] + ee_R[:, 0] @ gi[:3, 3]
        if self.real.all():
            joint_p, joint_R = ps.reshape(B, N * nj, 3), Rs.reshape(B, N * nj, 3, 3)
        else:
            joint_p, joint_R = ps[:, self.real], Rs[:, self.real]
        return Kinematics(
            base_p=base_p,
            base_R=base_R,
            joint_p=joint_p,
            joint_R=joint_R,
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
        N = self.n_arms
        z = kin.joint_R[..., :, 2]  # (B, n, 3)
        pe = np.repeat(kin.ee_p, self.arm_joints, axis=1)  # (B, n, 3): each joint's own end effector
        lin = np.cross(z, pe - kin.joint_p)  # (B, n, 3)
        Jm = np.zeros((B, N, 6, self.n))
        for k, sl in enumerate(self.slices):
            Jm[:, k, :3, sl] = np.swapaxes(lin[:, sl], -1, -2)
            Jm[:, k, 3:, sl] = np.swapaxes(z[:, sl], -1, -2)
        Jb = np.zeros((B, N, 6, 6))
        Jb[..., :3, :3] = np.eye(3)
        Jb[..., 3:, 3:] = np.eye(3)
        Jb[..., :3, 3:] = -skew(kin.ee_p - kin.base_p[:, None, :])
        return Jb.reshape(B, 6 * N, 6), Jm.reshape(B, 6 * N, self.n)
