"""Momentum of the whole closed chain and the generalized Jacobian (the paper's Eqs. 3-5).

[P; L] = H_bc xdot_b + H_mc thetadot, with P the total linear momentum [kg m/s] and L the
total angular momentum [N m s] about a stated point (default: the inertial origin), of the
base, every link and the target. The target moves rigidly with end effector 0 (the closed
chain makes every end effector agree on it), so it is treated as a body fixed to the last
link of arm 0. Set ``include_target=False`` for the reading of the paper's Eq. 3 that
leaves the target out (the plant always has it; the validation shows the difference).

Bodies are enumerated once: base, then each arm's links, then the target. Each body's
centre-of-mass velocity and angular velocity are linear in [xdot_b; thetadot]
(Jacobians Jv, Jw), and H = sum_i [m_i Jv_i ; R_i I_i R_i^T Jw_i + m_i [c_i - o]x Jv_i].
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from .kinematics import ChainModel, Kinematics
from .lie import skew

__all__ = ["MomentumModel", "Momentum"]


@dataclass
class Momentum:
    """Momentum matrices for a batch: H_b (B, 6, 6) = H_bc, H_m (B, 6, n) = H_mc, about the point
    passed to :meth:`MomentumModel.matrices`."""

    H_b: np.ndarray
    H_m: np.ndarray
    com: np.ndarray  # (B, 3) centre of mass of the whole system [m]


class MomentumModel:
    """Mass properties of a Robot laid out for batched momentum computation."""

    def __init__(self, chain: ChainModel, include_target: bool = True, target_arm: int = 0):
        self.chain = chain
        self.include_target = include_target
        robot = chain.robot
        n = chain.n
        masses, inertias, coms, frame, ancestors = [], [], [], [], []
        # base: frame index -1 (the base rotation), no ancestor joints
        base = robot.base.inertial
        masses.append(base.mass)
        inertias.append(base.inertia)
        coms.append(base.com)
        frame.append(-1)
        ancestors.append(np.zeros(n, dtype=bool))
        for k, arm in enumerate(robot.arms):
            first = chain.slices[k].start
            for i, joint in enumerate(arm.joints):
                masses.append(joint.link.mass)
                inertias.append(joint.link.inertia)
                coms.append(joint.link.com)
                frame.append(first + i)
                anc = np.zeros(n, dtype=bool)
                anc[first : first + i + 1] = True
                ancestors.append(anc)
        if include_target:
            target = robot.target.inertial
            masses.append(target.mass)
            inertias.append(target.inertia)
            coms.append(target.com)
            frame.append(-2)  # the target frame
            anc = np.zeros(n, dtype=bool)
            anc[chain.slices[target_arm]] = True  # rigid with that arm's end effector (default 0)
            ancestors.append(anc)
        self.mass = np.array(masses)
        self.inertia = np.array(inertias)  # (nb, 3, 3) in body frames
        self.com_local = np.array(coms)  # (nb, 3) in body frames
        self.frame = np.array(frame)
        self.ancestors = np.array(ancestors)  # (nb, n)
        self.total_mass = float(self.mass.sum())
        self.armature = robot.joint_armature  # (n,) drive inertia on the joint diagonal of M only

    def body_frames(self, kin: Kinematics) -> tuple[np.ndarray, np.ndarray]:
        """Rotation (B, nb, 3, 3) and centre of mass (B, nb, 3) of every body, inertial frame."""
        B = kin.joint_p.shape[0]
        nb = len(self.mass)
        R = np.empty((B, nb, 3, 3))
        p = np.empty((B, nb, 3))
        links = self.frame >= 0
        R[:, links] = kin.joint_R[:, self.frame[links]]
        p[:, links] = kin.joint_p[:, self.frame[links]]
        R[:, self.frame == -1] = kin.base_R[:, None]
        p[:, self.frame == -1] = kin.base_p[:, None]
        if self.include_target:
            R[:, self.frame == -2] = kin.target_R[:, None]
            p[:, self.frame == -2] = kin.target_p[:, None]
        c = p + np.einsum("bkij,kj->bki", R, self.com_local)
        return R, c

    def body_jacobians(self, kin: Kinematics) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Jv, Jw (B, nb, 3, 6 + n) of every body's com velocity and angular velocity, plus R, c."""
        R, c = self.body_frames(kin)
        B, nb = c.shape[:2]
        n = self.chain.n
        z = kin.joint_R[..., :, 2]  # (B, n, 3)
        pj = kin.joint_p  # (B, n, 3)
        Jv = np.zeros((B, nb, 3, 6 + n))
        Jw = np.zeros((B, nb, 3, 6 + n))
        Jv[..., :3] = np.eye(3)
        Jv[..., 3:6] = -skew(c - kin.base_p[:, None])
        Jw[..., 3:6] = np.eye(3)
        lin = np.cross(z[:, None, :, :], c[:, :, None, :] - pj[:, None, :, :])  # (B, nb, n, 3)
        mask = self.ancestors[None, :, :, None]
        Jv[..., 6:] = np.swapaxes(np.where(mask, lin, 0.0), -1, -2)
        Jw[..., 6:] = np.swapaxes(np.where(mask, z[:, None], 0.0), -1, -2)
        return Jv, Jw, R, c

    def matrices(self, kin: Kinematics, point: np.ndarray | None = None) -> Momentum:
        """H_bc and H_mc about `point` (B, 3) [m]; None means the inertial origin."""
        Jv, Jw, R, c = self.body_jacobians(kin)
        B = c.shape[0]
        o = np.zeros((B, 3)) if point is None else np.broadcast_to(np.asarray(point, float), (B, 3))
        m = self.mass[None, :, None, None]
        P = (m * Jv).sum(axis=1)
        Iw = R @ self.inertia[None] @ np.swapaxes(R, -1, -2)  # (B, nb, 3, 3)
        L = (Iw @ Jw).sum(axis=1) + (m * (skew(c - o[:, None]) @ Jv)).sum(axis=1)
        H = np.concatenate([P, L], axis=1)  # (B, 6, 6 + n)
        com = (self.mass[None, :, None] * c).sum(axis=1) / self.total_mass
        return Momentum(H_b=H[..., :6], H_m=H[..., 6:], com=com)

    def matrices_with_and_without_target(self, kin: Kinematics) -> tuple[Momentum, Momentum]:
        """H_bc, H_mc about the inertial origin with the target (rigid with `target_arm`) and
        without it, from one pass over the bodies (needs include_target)."""
        if not self.include_target:
            raise ValueError("matrices_with_and_without_target needs a model with the target")
        Jv, Jw, R, c = self.body_jacobians(kin)
        m = self.mass[None, :, None, None]
        Iw = R @ self.inertia[None] @ np.swapaxes(R, -1, -2)
        per_body = np.concatenate([m * Jv, Iw @ Jw + m * (skew(c) @ Jv)], axis=2)  # (B, nb, 6, 6 + n)
        H_robot = per_body[:, :-1].sum(axis=1)  # the target is the last body
        H = H_robot + per_body[:, -1]
        mc = self.mass[None, :, None] * c
        with_t = Momentum(H_b=H[..., :6], H_m=H[..., 6:], com=mc.sum(axis=1) / self.total_mass)
        robot_mass = self.total_mass - self.mass[-1]
        without = Momentum(H_b=H_robot[..., :6], H_m=H_robot[..., 6:], com=mc[:, :-1].sum(axis=1) / robot_mass)
        return with_t, without

    def mass_matrix(self, kin: Kinematics) -> np.ndarray:
        """Generalized inertia (B, 6 + n, 6 + n) in the coordinates [v_b; w_b; theta].

        The drives' reflected rotor inertia sits on the joint diagonal (MuJoCo's armature); it
        carries no momentum of the system (module docstring of mjspace.robot.description).
        """
        Jv, Jw, R, _ = self.body_jacobians(kin)
        Iw = R @ self.inertia[None] @ np.swapaxes(R, -1, -2)
        m = self.mass[None, :, None, None]
        Mv = (m * np.swapaxes(Jv, -1, -2) @ Jv).sum(axis=1)
        Mw = (np.swapaxes(Jw, -1, -2) @ Iw @ Jw).sum(axis=1)
        M = Mv + Mw
        j = np.arange(6, 6 + self.chain.n)
        M[:, j, j] += self.armature
        return M

    def joint_inertia_free_base(self, kin: Kinematics) -> np.ndarray:
        """Joint-space inertia with the base free (B, n, n): the Schur complement of the base block."""
        M = self.mass_matrix(kin)
        Mbb, Mbj, Mjj = M[:, :6, :6], M[:, :6, 6:], M[:, 6:, 6:]
        return Mjj - np.swapaxes(Mbj, -1, -2) @ np.linalg.solve(Mbb, Mbj)

    def momentum(
        self, kin: Kinematics, xdot_b: np.ndarray, thetadot: np.ndarray, point: npt.ArrayLike | None = None
    ) -> np.ndarray:
        """Total [P; L] (B, 6) for base twist (B, 6) and joint rates (B, n)."""
        mm = self.matrices(kin, None if point is None else np.asarray(point, dtype=float))
        return np.einsum("bij,bj->bi", mm.H_b, xdot_b) + np.einsum("bij,bj->bi", mm.H_m, thetadot)


def base_twist_from_joint_rates(mm: Momentum, thetadot: np.ndarray, momentum: np.ndarray | None = None) -> np.ndarray:
    """Base twist (B, 6) that keeps the total momentum at `momentum` (default 0): Eq. 4."""
    rhs = -np.einsum("bij,bj->bi", mm.H_m, thetadot)
    if momentum is not None:
        rhs = rhs + momentum
    return np.linalg.solve(mm.H_b, rhs[..., None])[..., 0]


def generalized_jacobian(Jb: np.ndarray, Jm: np.ndarray, mm: Momentum) -> np.ndarray:
    """J = J_m - J_b H_bc^-1 H_mc (Eq. 5), batched: (B, 6N, n)."""
    return Jm - Jb @ np.linalg.solve(mm.H_b, mm.H_m)


__all__ += ["base_twist_from_joint_rates", "generalized_jacobian"]
