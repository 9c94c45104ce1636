"""The kinematic plant: the paper's kind of simulation, beside the MuJoCo closed loop.

The commanded joint rates are integrated exactly and the generalized Jacobian's momentum
model (Eq. 4) gives the base's motion; there are no dynamics, servos or welds. State: base
pose (r_b, R_b) and joint angles theta; the joint rates are the controller's command, held
over each control period (zero-order hold), so

    theta(t) = theta_k + u (t - t_k)                                          (exact)
    R_b'     = R_b [w_b^B(theta(t), u)]x,   w_b^B from xdot_b^B = -H_bc^-1 H_mc u

with the base twist xdot_b^B expressed in the base frame, where it depends on theta and u
only (the momentum model is equivariant under a rigid rotation of the whole system). The
attitude ODE is linear and time-dependent; it is integrated with the fourth-order Magnus
expansion at the two Gauss-Legendre nodes (every update an exp on SO(3), so R_b stays a
rotation to round-off), step `timestep` (default: the control period; measured order 4.00,
tests/test_kinematic_plant.py). The base position needs no integration: with zero linear
momentum the system's centre of mass stays where it started, r_b = c_0 - R_b c^B(theta).

Each step also integrates the same interval with half the step and records the difference
(step doubling: ~15/16 of the coarse step's error) as the integration-error estimate that
`mjspace validate` judges. Momentum is zero by construction: the base twist is defined by it.

The end effectors: the target moves rigidly with end effector 0 (as in the analytical
model); `weld_violation` reports how far end effector 1 is from its grasp frame on that
target (the closure error the commanded rates leave, which only the pose feedback corrects).

A MuJoCo model of the same robot is kept for names, logs and the scene: every state is
written into its MjData (qpos, qvel, body poses by mj_kinematics), so the recorders and
`momentum()` (MuJoCo's mj_subtreeVel at the kinematic state) work unchanged.

The model pass (`model`): "compiled" evaluates the step's joint vectors with the compiled chain
evaluator (mjspace.model.compiled_evaluator: xdot_b = -K u with K = S_tot^-1 H^T and the centre of
mass from the whole system's spatial inertia, all of a step's vectors in one call of its base_maps;
the end effectors' twists from the generalized Jacobian at the new state),
"numpy" with the batched numpy model (ChainModel, MomentumModel). The two agree to round-off
(tests/sim/test_kinematic_plant.py); the factory passes the run's controller.evaluator, so a run
with the numpy evaluator computes nothing compiled.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path

import mujoco
import numpy as np
import numpy.typing as npt

from ..model.kinematics import ChainModel
from ..model.lie import cross3, mat_to_quat, quat_to_mat, rotation_error, so3_exp_one, so3_log
from ..model.momentum import MomentumModel
from ..robot.schema import RobotDescription
from .plant import DEFAULT_MODEL, Plant, PlantState

__all__ = ["KinematicPlant", "INTEGRATOR"]

INTEGRATOR = "Magnus-4 on SO(3) (2 Gauss nodes); joints exact; base position from the fixed centre of mass"
_C1, _C2 = 0.5 - math.sqrt(3.0) / 6.0, 0.5 + math.sqrt(3.0) / 6.0  # Gauss-Legendre nodes on [0, 1]
_K = math.sqrt(3.0) / 12.0  # Magnus commutator weight


def magnus4(R: np.ndarray, h: float, w1: Sequence[float], w2: Sequence[float]) -> np.ndarray:
    """One fourth-order Magnus step of R' = R [w(t)]x (w in the body frame [rad/s]) over h [s],
    from w at the Gauss nodes t + c1 h and t + c2 h: R exp([h (w1 + w2)/2 + sqrt(3)/12 h^2 w1 x w2]x).

    The exponent on Python floats: numpy's elementwise operations and np.cross's products and
    differences in their order, so bit for bit what numpy gives, at a tenth of its overhead."""
    a0, a1, a2 = w1
    b0, b1, b2 = w2
    half, k = 0.5 * h, _K * h * h
    return R @ so3_exp_one(
        half * (a0 + b0) + k * (a1 * b2 - a2 * b1),
        half * (a1 + b1) + k * (a2 * b0 - a0 * b2),
        half * (a2 + b2) + k * (a0 * b1 - a1 * b0),
    )


class KinematicPlant:
    """Commanded joint rates integrated exactly, base motion from Eq. 4 (zero momentum)."""

    kind = "kinematic"
    integrator_name = INTEGRATOR

    def __init__(
        self,
        robot: RobotDescription,
        model_path: str | Path = DEFAULT_MODEL,
        timestep: float = 0.01,
        set_target: bool = False,
        model: str = "compiled",
    ):
        """set_target: the MuJoCo model's target gets `robot`'s (mjspace.sim.plant.Plant).
        model: "compiled" or "numpy", the implementation of the model pass (module docstring)."""
        if model not in ("compiled", "numpy"):
            raise ValueError(f"model: {model!r}; valid: 'compiled', 'numpy'")
        # the MuJoCo model of the same robot: names, logs and the scene only; never stepped
        self.mujoco = Plant(robot, model_path, set_target=set_target)
        self.model, self.data = self.mujoco.model, self.mujoco.data
        self.model_path = self.mujoco.model_path
        self.robot = robot
        self.chain = ChainModel(robot)
        self.momentum_model = MomentumModel(self.chain, include_target=True)
        self.evaluator = None
        if model == "compiled":
            from ..model.compiled_evaluator import CompiledChainEvaluator

            # warm=False: the first call loads the state kernel (the run's controller warms it up anyway);
            # the batched pass's kernel (chain_maps, the servo model's too): loaded (or compiled, once) here
            self.evaluator = CompiledChainEvaluator(self.chain, self.momentum_model, np.ones(self.chain.n), warm=False)
            self.evaluator.base_maps(np.zeros((1, self.chain.n)))
        self._h = float(timestep)
        self.time = 0.0
        self.error_estimate = 0.0  # attitude error estimate of the last step() [rad]

    @property
    def timestep(self) -> float:
        """Integration step [s]."""
        return self._h

    @property
    def model_hash(self) -> str:
        return self.mujoco.model_hash

    # ------------------------------------------------------------------ the model in the base frame
    def _base_frame(self, theta: np.ndarray, u: np.ndarray):
        """Base twist [v; w] (B, 6) and centre-of-mass offset (B, 3), both in the base frame, at joint
        vectors theta (B, n) with joint rates u (n,) and zero momentum (Eq. 4)."""
        B = theta.shape[0]
        if self.evaluator is not None:
            xb, com = np.empty((B, 6)), np.empty((B, 3))
            maps = self.evaluator.base_maps(theta)  # the base at the origin: its twist is -K u
            if maps is None:  # a factorisation failed: each state's own (the numpy path's there)
                sts = [self.evaluator.state(np.zeros(3), np.eye(3), th) for th in theta]
                maps = (np.array([st.K for st in sts]), np.array([st.S[-1] for st in sts]))
            for i in range(B):
                xb[i] = -(maps[0][i] @ u)
                com[i] = _centre_of_mass(maps[1][i])
            return xb, com
        kin = self.chain.fk(np.zeros((B, 3)), np.broadcast_to(np.eye(3), (B, 3, 3)), theta)
        mm = self.momentum_model.matrices(kin)
        xb = -np.linalg.solve(mm.H_b, (mm.H_m @ u)[..., None])[..., 0]
        return xb, mm.com

    def _world(self):
        """At the state (r, R, theta, u, base_twist): the target pose, the end effectors' poses (N, 3),
        (N, 3, 3) and end effector 0's twist [v; w] (inertial)."""
        r, R, u = self.r, self.R, self.u
        if self.evaluator is not None:
            st = self.evaluator.state(r, R, self.theta)
            # J: the end effectors' twists per joint rate with the base moving by Eq. 4, as here
            return st.target_p, st.target_R, st.ee_p, st.ee_R, st.J[:6] @ u
        kin = self.chain.fk1(r, R, self.theta)
        Jb, Jm = self.chain.jacobians(kin)
        e0 = Jb[0, :6] @ self.base_twist + Jm[0, :6] @ u
        return kin.target_p[0], kin.target_R[0], kin.ee_p[0], kin.ee_R[0], e0

    # ------------------------------------------------------------------ the plant interface
    def reset(
        self,
        theta: np.ndarray,
        target_pos: npt.ArrayLike,
        target_quat: npt.ArrayLike = (1.0, 0.0, 0.0, 0.0),
        base_pos: npt.ArrayLike = (0.0, 0.0, 0.0),
        base_quat: npt.ArrayLike = (1.0, 0.0, 0.0, 0.0),
        thetadot: npt.ArrayLike | None = None,
        base_twist: npt.ArrayLike | None = None,
        target_twist: npt.ArrayLike | None = None,
    ) -> None:
        """Place the system at base pose and joint angles [rad], joints moving at `thetadot` [rad/s]
        (at rest if None). The target pose and the twists follow from these (target rigid with end
        effector 0, zero momentum); the arguments exist for the MuJoCo plant's interface."""
        self.time = 0.0
        self.theta = np.array(theta, dtype=float)
        self.R = quat_to_mat(np.asarray(base_quat, dtype=float))
        self.r = np.array(base_pos, dtype=float)
        self.u = np.zeros(self.chain.n) if thetadot is None else np.array(thetadot, dtype=float)
        _, com = self._base_frame(self.theta[None], self.u)
        self.com0 = self.r + self.R @ com[0]  # the system's centre of mass: fixed (P = 0)
        self.error_estimate = 0.0
        self._sync()

    def command(self, thetadot_cmd: np.ndarray) -> None:
        """Joint rates [rad/s], held until the next command."""
        self.u = np.array(thetadot_cmd, dtype=float)

    def step(self, n: int = 1) -> str | None:
        """Advance n integration steps with the held command. One batched model pass evaluates the
        Gauss nodes of the n steps, of the 2n half steps (the error estimate) and the end point."""
        h, u, th = self._h, self.u, self.theta
        nodes = np.array([_C1, _C2])
        frac = np.concatenate(
            [(np.arange(n)[:, None] + nodes).ravel(), ((np.arange(2 * n)[:, None] + nodes) / 2.0).ravel(), [float(n)]]
        )
        xb, com = self._base_frame(th[None] + (frac * h)[:, None] * u[None], u)
        w = xb[:, 3:].tolist()
        R = self.R
        for i in range(n):
            R = magnus4(R, h, w[2 * i], w[2 * i + 1])
        R_half = self.R
        for i in range(n, 3 * n):
            R_half = magnus4(R_half, 0.5 * h, w[2 * i], w[2 * i + 1])
        self.error_estimate = float(np.linalg.norm(so3_log(R @ R_half.T)))
        self.R = R
        self.theta = th + (n * h) * u
        self.time += n * h
        self.r = self.com0 - self.R @ com[-1]
        self._sync(xb[-1:])  # the batch's end point is the new theta: its base twist, not computed again
        return None

    def _sync(self, xb: np.ndarray | None = None) -> None:
        """The state in mjspace's conventions, and written into MjData for the logs; `xb` (1, 6): the
        base-frame base twist at the state, if known (the batched model gives each state's rows bit
        for bit as alone)."""
        if xb is None:
            xb, _ = self._base_frame(self.theta[None], self.u)
        R, r = self.R, self.r
        self.base_twist = np.concatenate([R @ xb[0, :3], R @ xb[0, 3:]])
        tp, tR, ee_p, ee_R, e0 = self._world()
        self._ee = ee_p, ee_R
        self.target_pos, self.target_R = tp, tR
        self.target_twist = np.concatenate([e0[:3] + cross3(e0[3:], tp - ee_p[0]), e0[3:]])
        self.base_quat, self.target_quat = mat_to_quat(R), mat_to_quat(tR)
        p, d = self.mujoco, self.data
        d.time = self.time
        d.qpos[p.base_qpos : p.base_qpos + 3] = r
        d.qpos[p.base_qpos + 3 : p.base_qpos + 7] = self.base_quat
        d.qpos[p.joint_qpos] = self.theta
        d.qpos[p.target_qpos : p.target_qpos + 3] = tp
        d.qpos[p.target_qpos + 3 : p.target_qpos + 7] = self.target_quat
        d.qvel[p.base_dof : p.base_dof + 3] = self.base_twist[:3]
        d.qvel[p.base_dof + 3 : p.base_dof + 6] = xb[0, 3:]  # MuJoCo: angular velocity in the body frame
        d.qvel[p.joint_dof] = self.u
        d.qvel[p.target_dof : p.target_dof + 3] = self.target_twist[:3]
        d.qvel[p.target_dof + 3 : p.target_dof + 6] = tR.T @ self.target_twist[3:]
        mujoco.mj_kinematics(self.model, d)
        mujoco.mj_comPos(self.model, d)
        mujoco.mj_comVel(self.model, d)

    def state(self) -> PlantState:
        return PlantState(
            time=self.time,
            base_pos=self.r.copy(),
            base_quat=self.base_quat.copy(),
            base_twist=self.base_twist.copy(),
            theta=self.theta.copy(),
            thetadot=self.u.copy(),
            target_pos=self.target_pos.copy(),
            target_quat=self.target_quat.copy(),
            target_twist=self.target_twist.copy(),
            base_R=quat_to_mat(self.base_quat),
            target_R=quat_to_mat(self.target_quat),
        )

    def momentum(self) -> tuple[np.ndarray, np.ndarray]:
        """MuJoCo's total [P; L] (L about the centre of mass) at the kinematic state, and that centre [m]:
        an independent evaluation of what is zero by construction."""
        return self.mujoco.momentum()

    def obstacle_state(self) -> tuple[np.ndarray, np.ndarray]:
        """No floating obstacles on this plant (build_plant rejects them)."""
        return np.zeros((0, 7)), np.zeros((0, 6))

    def weld_violation(self) -> tuple[float, float]:
        """Closure error: end effector k >= 1 against its grasp frame on the target carried by end
        effector 0, the largest over k: position [m], rotation [rad]."""
        (ee_p, ee_R), T = self._ee, self.chain.grasp
        tp, tR = self.target_pos, self.target_R
        ep, er = 0.0, 0.0
        for k in range(1, self.chain.n_arms):
            p_des = tp + tR @ T[k][:3, 3]
            R_des = tR @ T[k][:3, :3]
            ep = max(ep, float(np.linalg.norm(ee_p[k] - p_des)))
            er = max(er, float(np.linalg.norm(rotation_error(R_des, ee_R[k]))))
        return ep, er


def _centre_of_mass(S: np.ndarray) -> np.ndarray:
    """The centre of mass [m] of a spatial inertia about the origin, S = [[m I, -[h]x], [[h]x, .]]
    with h = m c (mjspace.model.evaluator._inertia_map)."""
    hx = S[3:, :3]
    return np.array([hx[2, 1], hx[0, 2], hx[1, 0]]) / S[0, 0]
