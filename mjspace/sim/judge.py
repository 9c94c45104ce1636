"""The judge: what validation needs at one plant state, from MuJoCo and from the analytical model.

One function for the run and for ``mjspace validate``: the loop reads the plant's own figures
(:meth:`Judge.plant_figures`) every step and the analytical model's in batches of steps
(:meth:`Judge.model_momenta`, the same numpy model: one batched call costs what a few
single ones do); the validator puts a logged ``qpos``/``qvel`` into a plant built from the
MJCF attached to the log and calls :meth:`Judge.figures`, the same code on one state. Each
state's figures are bit for bit the same either way, so a stored figure and its
recomputation can only differ if the log was changed.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import mujoco
import numpy as np

from ..model.kinematics import ChainModel
from ..model.lie import cross_rows
from ..model.momentum import MomentumModel, base_twist_from_joint_rates
from .plant import Plant, PlantInterface, PlantState

__all__ = ["Judge", "JudgeFigures", "PlantFigures", "FIGURE_KEYS"]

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


@dataclass
class PlantFigures:
    """The part of the figures read from the plant itself (available at once, every step)."""

    momentum_plant: np.ndarray  # (6,) [P; L] from MuJoCo, L about the system's COM
    weld_err_pos: float  # [m]
    weld_err_rot: float  # [rad]

    def judged(self, h_model: np.ndarray, pred: np.ndarray, scale: float, pred_ctl: np.ndarray) -> JudgeFigures:
        """All the figures, with the analytical model's at the same state."""
        return JudgeFigures(self.momentum_plant, h_model, scale, pred, pred_ctl, self.weld_err_pos, self.weld_err_rot)


def _matvec(A: np.ndarray, x: np.ndarray) -> np.ndarray:
    """(B, m, k) @ (B, k) -> (B, m), each row bit for bit A[b] @ x[b] (np.einsum is not)."""
    return (A @ x[..., None])[..., 0]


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
        Eq. 4 with the controller's model (:meth:`model_momenta` of one state)."""
        h, pred, scale, pred_ctl = self.model_momenta([st])
        return h[0], pred[0], float(scale[0]), pred_ctl[0]

    def model_momenta(self, states: Sequence[PlantState]) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """:meth:`model_momentum` of B states at once: [P; L] (B, 6), Eq. 4's base twist (B, 6),
        the scale (B,), Eq. 4 with the controller's model (B, 6). The analytical model is batched
        numpy; every state's figures are bit for bit those of the state alone (numpy's batched
        matmul and LAPACK solve work slice by slice, tests/sim/test_judge.py), so the loop can
        judge its steps in batches and ``validate`` one state at a time."""

        def stack(name: str) -> np.ndarray:  # np.array of equal-shaped arrays: np.stack's values, faster
            return np.array([getattr(s, name) for s in states])

        base_pos, base_R, theta = stack("base_pos"), stack("base_R"), stack("theta")
        xb, thetadot = stack("base_twist"), stack("thetadot")
        t_R, t_p, t_twist = stack("target_R"), stack("target_pos"), stack("target_twist")
        kin = self.chain.fk(base_pos, base_R, theta)
        # one pass over the bodies: the closed chain (target rigid with arm 0) and the robot alone
        mmc, mm = self.with_target.matrices_with_and_without_target(kin)  # about the origin
        target = self.robot.target.inertial
        m_t = target.mass
        I_t = t_R @ target.inertia @ np.swapaxes(t_R, 1, 2)
        c_t = t_p + t_R @ target.com  # the target's centre of mass
        m_r = self.robot_only.total_mass
        com = (m_r * mm.com + m_t * c_t) / (m_r + m_t)
        h = _matvec(mm.H_b, xb) + _matvec(mm.H_m, thetadot)
        w = t_twist[:, 3:]
        v = t_twist[:, :3] + cross_rows(w, c_t - t_p)  # velocity of the target's centre of mass
        h = h + np.concatenate([m_t * v, _matvec(I_t, w) + m_t * cross_rows(c_t, v)], axis=1)
        h[:, 3:] -= cross_rows(com, h[:, :3])  # L about the centre of mass: L_c = L_0 - c x P
        # Closed-chain prediction of the base twist (Eq. 4, zero momentum), the target rigid with arm 0.
        pred = base_twist_from_joint_rates(mmc, thetadot)
        # momentum the base twist carries (a norm per state: the batched norm sums in another order;
        # np.linalg.norm of a vector is sqrt(x.dot(x)), here without its dispatch)
        scale = np.array([math.sqrt(x.dot(x)) for x in _matvec(mmc.H_b, xb)])
        if self.controller_has_target:
            pred_ctl = pred
        else:  # the controller's own reading of Eq. 4 (target left out): what it believes the base does
            pred_ctl = base_twist_from_joint_rates(mm, thetadot)
        return h, pred, scale, pred_ctl

    def figures(self, plant: PlantInterface, st: PlantState | None = None) -> JudgeFigures:
        """Every validation figure at the plant's current state (its derived quantities up to date;
        `st`: that state, if already read)."""
        if st is None:
            st = plant.state()
        h_model, pred, scale, pred_ctl = self.model_momentum(st)
        return self.plant_figures(plant).judged(h_model, pred, scale, pred_ctl)

    @staticmethod
    def plant_figures(plant: PlantInterface) -> PlantFigures:
        """The figures MuJoCo gives at the plant's current state (the analytical ones come after)."""
        h_plant, _ = plant.momentum()
        ep, er = plant.weld_violation()
        return PlantFigures(h_plant, ep, er)

    @staticmethod
    def load_state(plant: Plant, qpos: np.ndarray, qvel: np.ndarray, time: float = 0.0) -> None:
        """Put a logged MuJoCo state into the plant and refresh what depends on it."""
        m, d = plant.model, plant.data
        d.qpos[:] = qpos
        d.qvel[:] = qvel
        d.time = time
        mujoco.mj_forward(m, d)
