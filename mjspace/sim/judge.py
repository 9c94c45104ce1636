"""The judge: what validation needs at one plant state, from MuJoCo and from the analytical model.

One function for the run and for ``mjspace validate``: the loop calls :meth:`Judge.figures`
on the live plant; the validator puts a logged ``qpos``/``qvel`` into a plant built from
the MJCF attached to the log and calls the same method. So a stored figure and its
recomputation can only differ if the log was changed.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from ..model.kinematics import ChainModel
from ..model.momentum import MomentumModel, base_twist_from_joint_rates
from .plant import Plant, PlantInterface, PlantState

__all__ = ["Judge", "JudgeFigures", "FIGURE_KEYS"]

# Trace rows that Judge.figures fills (the stored figures validate re-derives).
FIGURE_KEYS = (
    "momentum_plant",
    "momentum_model",
    "momentum_scale",
    "base_twist_pred",
    "base_twist_pred_controller",
    "weld_err_pos",
    "weld_err_rot",
)


@dataclass
class JudgeFigures:
    momentum_plant: np.ndarray  # (6,) [P; L] from MuJoCo, L about the system's COM
    momentum_model: np.ndarray  # (6,) the same from the analytical model at the plant's state
    momentum_scale: float  # |H_bc xdot_b| [kg m/s, N m s mixed norm]
    base_twist_pred: np.ndarray  # (6,) Eq. 4 with the judge's model (target in)
    base_twist_pred_controller: np.ndarray  # (6,) Eq. 4 with the controller's momentum model
    weld_err_pos: float  # [m]
    weld_err_rot: float  # [rad]


class Judge:
    """Momentum and weld figures of a plant state; `controller_has_target` picks the controller's model."""

    def __init__(self, chain: ChainModel, controller_has_target: bool = True):
        self.chain = chain
        self.robot = chain.robot
        self.with_target = MomentumModel(chain, include_target=True)
        self.robot_only = MomentumModel(chain, include_target=False)
        self.controller_has_target = controller_has_target

    def model_momentum(self, st: PlantState) -> tuple[np.ndarray, np.ndarray, float, np.ndarray]:
        """Analytical [P; L] at the plant's state (target with its own measured twist), about the COM,
        the base twist Eq. 4 predicts, |H_bc xdot_b| (the scale for relative comparisons), and
        Eq. 4 with the controller's model."""
        kin = self.chain.fk1(st.base_pos, st.base_R, st.theta)
        # one pass over the bodies: the closed chain (target rigid with arm 0) and the robot alone
        mmc, mm = self.with_target.matrices_with_and_without_target(kin)  # about the origin
        target = self.robot.target.inertial
        m_t = target.mass
        I_t = st.target_R @ target.inertia @ st.target_R.T
        c_t = st.target_pos + st.target_R @ target.com  # the target's centre of mass
        m_r = self.robot_only.total_mass
        com = (m_r * mm.com[0] + m_t * c_t) / (m_r + m_t)
        h = mm.H_b[0] @ st.base_twist + mm.H_m[0] @ st.thetadot
        w = st.target_twist[3:]
        v = st.target_twist[:3] + np.cross(w, c_t - st.target_pos)  # velocity of the target's centre of mass
        h = h + np.concatenate([m_t * v, I_t @ w + m_t * np.cross(c_t, v)])
        h[3:] -= np.cross(com, h[:3])  # L about the centre of mass: L_c = L_0 - c x P
        # Closed-chain prediction of the base twist (Eq. 4, zero momentum), the target rigid with arm 0.
        pred = base_twist_from_joint_rates(mmc, st.thetadot[None])[0]
        scale = float(np.linalg.norm(mmc.H_b[0] @ st.base_twist))  # momentum the base twist carries
        if self.controller_has_target:
            pred_ctl = pred
        else:  # the controller's own reading of Eq. 4 (target left out): what it believes the base does
            pred_ctl = base_twist_from_joint_rates(mm, st.thetadot[None])[0]
        return h, pred, scale, pred_ctl

    def figures(self, plant: PlantInterface) -> JudgeFigures:
        """Every validation figure at the plant's current state (its derived quantities up to date)."""
        st = plant.state()
        h_plant, _ = plant.momentum()
        h_model, pred, scale, pred_ctl = self.model_momentum(st)
        ep, er = plant.weld_violation()
        return JudgeFigures(h_plant, h_model, scale, pred, pred_ctl, ep, er)

    @staticmethod
    def load_state(plant: Plant, qpos: np.ndarray, qvel: np.ndarray, time: float = 0.0) -> None:
        """Put a logged MuJoCo state into the plant and refresh what depends on it."""
        m, d = plant.model, plant.data
        d.qpos[:] = qpos
        d.qvel[:] = qvel
        d.time = time
        mujoco.mj_forward(m, d)
