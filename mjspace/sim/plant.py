"""The MuJoCo plant: load the model, reset to a grasp, apply joint-rate commands, read state.

This is the only module that turns MuJoCo's conventions into mjspace's: the free joint's
angular velocity is stored by MuJoCo in the BODY frame and is returned here in the
inertial frame. The controllers never see MjData.

Stepping: one call of :meth:`Plant.step` runs a control period's physics steps in C
(``mj_step(m, d, n)``). After a command change of du [rad/s] (the largest over the joints)
each step is split in k = ceil((du / COMMAND_JUMP_REF)^(1/4)): RK4's error over the period
grows as du h^4, so a jump of any size costs no more momentum than one of COMMAND_JUMP_REF
at the model's step (README, "The plant"). Smooth commands keep k = 1.
"""

from __future__ import annotations

import hashlib
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Protocol

import mujoco
import numpy as np
import numpy.typing as npt

from ..control import model_cache
from ..control.clearance import Obstacle, add_obstacles
from ..errors import ConfigError, ModelError
from ..model.evaluator import rotation_vectors
from ..model.lie import mat_to_quat, quat_to_mat
from ..robot.schema import RobotDescription
from ..scenario.names import INTEGRATORS as INTEGRATOR_NAMES
from .mjcf import MJCF_DIR, ROBOT_FILE, SCENE_FILE, PlantSettings

__all__ = ["Plant", "PlantInterface", "PlantState", "DEFAULT_MODEL"]

DEFAULT_MODEL = MJCF_DIR / SCENE_FILE
# MuJoCo's integrator names (one list, in scenario_io) -> enum values
INTEGRATORS = {name: getattr(mujoco.mjtIntegrator, f"mjINT_{name.upper()}") for name in INTEGRATOR_NAMES}
_BADQACC = int(mujoco.mjtWarning.mjWARN_BADQACC)  # the warning MuJoCo raises on a diverging state
COMMAND_JUMP_REF = 0.05  # [rad/s] a set-point change the model's step integrates without refinement


def refinement(jump: float) -> int:
    """Steps to split each physics step in after a set-point change of `jump` [rad/s]."""
    return max(1, math.ceil((jump / COMMAND_JUMP_REF) ** 0.25)) if jump > COMMAND_JUMP_REF else 1


def _with_target(spec: mujoco.MjSpec, robot: RobotDescription) -> mujoco.MjSpec:
    """The spec with the description's target inertial and grasp-site frames (ModelError if absent)."""
    body = spec.body("target")
    if body is None:
        raise ModelError("the model has no body named 'target'")
    t = robot.target.inertial
    I = np.asarray(t.inertia, float)
    body.explicitinertial = True
    body.mass = t.mass
    body.ipos = np.asarray(t.com, float)
    if np.count_nonzero(I - np.diag(np.diagonal(I))) == 0:
        moments, axes = np.diagonal(I).copy(), np.eye(3)
    else:  # principal moments and axes (a proper rotation)
        moments, axes = np.linalg.eigh(I)
        if np.linalg.det(axes) < 0:
            axes[:, 0] = -axes[:, 0]
    body.inertia = moments
    body.iquat = mat_to_quat(axes)
    for arm in robot.arms:
        site = spec.site(f"target/grasp_{arm.name}")
        if site is None:
            raise ModelError(f"the model has no site named 'target/grasp_{arm.name}'")
        site.pos = arm.grasp[:3, 3]
        site.quat = mat_to_quat(arm.grasp[:3, :3])
    return spec


@dataclass
class PlantState:
    """The measured state, inertial frame, SI units, quaternions [w, x, y, z]; the attitudes
    also as rotation matrices (body -> inertial), converted once per reading."""

    time: float
    base_pos: np.ndarray
    base_quat: np.ndarray
    base_twist: np.ndarray  # [v; w], w inertial
    theta: np.ndarray
    thetadot: np.ndarray
    target_pos: np.ndarray
    target_quat: np.ndarray
    target_twist: np.ndarray  # [v; w], w inertial
    base_R: np.ndarray
    target_R: np.ndarray


class PlantInterface(Protocol):
    """What the loop, the recorders and the run folder use of a plant (MuJoCo or kinematic).

    `model`/`data`: a MuJoCo model of the robot and its data at the current state (the logs'
    scene and body poses); `timestep` [s]: the plant's step, of which the control period is a
    whole multiple; `kind`: "mujoco" | "kinematic".
    """

    kind: str
    model: mujoco.MjModel
    data: mujoco.MjData
    model_path: Path

    @property
    def timestep(self) -> float: ...
    @property
    def integrator_name(self) -> str: ...
    @property
    def model_hash(self) -> str: ...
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
    ) -> None: ...
    def command(self, thetadot_cmd: np.ndarray) -> None: ...
    def step(self, n: int = 1) -> str | None: ...
    def state(self) -> PlantState: ...
    def momentum(self) -> tuple[np.ndarray, np.ndarray]: ...
    def weld_violation(self) -> tuple[float, float]: ...
    def obstacle_state(self) -> tuple[np.ndarray, np.ndarray]: ...


class Plant:
    """A MuJoCo simulation of the robot in `robot`, checked for every name the code needs.

    servo_time_constant [s]: when given, every joint-rate servo's gain (and its damping bias)
    is scaled by tau_MJCF / servo_time_constant, tau_MJCF = the generated MJCF's 10 ms
    (kv_j = I_j / tau, mjspace.mjcf.servo_gains).
    """

    kind = "mujoco"

    def __init__(
        self,
        robot: RobotDescription,
        model_path: str | Path = DEFAULT_MODEL,
        integrator: str | None = None,
        timestep: float | None = None,
        servo_time_constant: float | None = None,
        set_target: bool = False,
        obstacles: tuple[Obstacle, ...] = (),
    ):
        """set_target: give the file's target the description's mass, centre of mass, inertia and
        grasp frames (the scenario's [target]); the file is then edited as an MjSpec and recompiled.
        obstacles: the scenario's obstacles (control.clearance.add_obstacles): each floating one a
        free body after the robot (its figures leave them out: `momentum` is the robot's and the
        target's), each static one a world geom out of contact (drawn in the logs' scenes).
        The servo gains stay the file's, tuned for the file's target: a heavier target makes the
        joints that carry it answer more slowly (README, heavy_target_circle)."""
        model_path = Path(model_path)
        if not model_path.exists():
            raise ModelError(f"model file {model_path} does not exist (the default is {DEFAULT_MODEL})")

        def build() -> mujoco.MjModel:
            if not (set_target or obstacles):
                return mujoco.MjModel.from_xml_path(str(model_path))
            spec = mujoco.MjSpec.from_file(str(model_path))
            spec = _with_target(spec, robot) if set_target else spec
            add_obstacles(spec, obstacles)
            return spec.compile()

        # what build() reads beyond the file: the description's target and grasps, the obstacles
        target = (robot.target.inertial, [(a.name, a.grasp) for a in robot.arms]) if set_target else None
        try:
            # the compiled file and edits (modelcheck.check_plant's memo; the changes below are the plant's own)
            self.model_key = model_cache.key(model_path, ("plant", target, tuple(obstacles)))
            self.model = model_cache.compiled(self.model_key, build)
        except ConfigError:  # an obstacle's name (a ValueError too): the scenario's fault, not the file's
            raise
        except ValueError as exc:
            raise ModelError(f"MuJoCo could not load {model_path}: {exc}") from None
        self.model_path = model_path
        self.robot = robot
        self.obstacles = tuple(ob for ob in obstacles if ob.floating)  # the free bodies, in order
        self._floating_names = [ob.label(i) for i, ob in enumerate(obstacles) if ob.floating]
        m = self.model
        if integrator is not None:
            if integrator not in INTEGRATORS:
                raise ModelError(f"unknown integrator {integrator!r} (valid: {', '.join(INTEGRATORS)})")
            m.opt.integrator = INTEGRATORS[integrator]
        if timestep is not None:
            m.opt.timestep = timestep
        self.timestep = float(m.opt.timestep)  # [s] the model's step, before refinement
        self.data = mujoco.MjData(m)
        self._resolve_names()
        self._jump = 0.0  # largest set-point change since the last step() [rad/s]
        self.steps_taken = 0  # physics steps so far
        self.refined_periods = 0  # step() calls that refined the step
        self.max_refinement = 1
        self.refine_after_jumps = True  # False: every step at the model's timestep
        if servo_time_constant is not None:
            scale = PlantSettings().servo_time_constant / servo_time_constant
            m.actuator_gainprm[self.actuators, 0] *= scale
            m.actuator_biasprm[self.actuators, 2] *= scale

    @property
    def integrator_name(self) -> str:
        return mujoco.mjtIntegrator(self.model.opt.integrator).name.replace("mjINT_", "")

    # ------------------------------------------------------------------ names
    def _id(self, kind: mujoco.mjtObj, name: str, what: str) -> int:
        i = mujoco.mj_name2id(self.model, kind, name)
        if i < 0:
            count = {
                mujoco.mjtObj.mjOBJ_BODY: self.model.nbody,
                mujoco.mjtObj.mjOBJ_JOINT: self.model.njnt,
                mujoco.mjtObj.mjOBJ_SITE: self.model.nsite,
                mujoco.mjtObj.mjOBJ_ACTUATOR: self.model.nu,
                mujoco.mjtObj.mjOBJ_EQUALITY: self.model.neq,
            }[kind]
            names = [mujoco.mj_id2name(self.model, kind, k) for k in range(count)]
            raise ModelError(
                f"{self.model_path.name}: no {what} named {name!r} (the model has: {', '.join(map(str, names))})"
            )
        return i

    def _resolve_names(self) -> None:
        m, J = self.model, mujoco.mjtObj
        self.base_body = self._id(J.mjOBJ_BODY, "base", "body")
        self.target_body = self._id(J.mjOBJ_BODY, "target", "body")
        base_jnt = self._id(J.mjOBJ_JOINT, "base", "joint")
        target_jnt = self._id(J.mjOBJ_JOINT, "target", "joint")
        for j, name in ((base_jnt, "base"), (target_jnt, "target")):
            if m.jnt_type[j] != mujoco.mjtJoint.mjJNT_FREE:
                raise ModelError(f"joint {name!r} must be a free joint")
        self.base_qpos = m.jnt_qposadr[base_jnt]
        self.base_dof = m.jnt_dofadr[base_jnt]
        self.target_qpos = m.jnt_qposadr[target_jnt]
        self.target_dof = m.jnt_dofadr[target_jnt]
        names = self.robot.joint_names()
        jids = [self._id(J.mjOBJ_JOINT, n, "joint") for n in names]
        self.joint_qpos = np.array([m.jnt_qposadr[j] for j in jids])
        self.joint_dof = np.array([m.jnt_dofadr[j] for j in jids])
        self.actuators = np.array([self._id(J.mjOBJ_ACTUATOR, n, "actuator") for n in self.robot.actuator_names()])
        self.ee_sites = [self._id(J.mjOBJ_SITE, f"{a.name}/ee", "site") for a in self.robot.arms]
        self.grasp_sites = [self._id(J.mjOBJ_SITE, f"target/grasp_{a.name}", "site") for a in self.robot.arms]
        self.welds = [self._weld(a.name, e, g) for a, e, g in zip(self.robot.arms, self.ee_sites, self.grasp_sites)]
        self._ee_rows, self._grasp_rows = np.array(self.ee_sites), np.array(self.grasp_sites)  # (a list indexes slower)
        self._weld_rows = np.concatenate([self._ee_rows, self._grasp_rows])  # both in one gather
        b, t, bd, td = (int(a) for a in (self.base_qpos, self.target_qpos, self.base_dof, self.target_dof))
        # state(): base position, quaternion, target position, quaternion in qpos; base, target twist in qvel
        self._state_slices = (
            *(slice(b, b + 3), slice(b + 3, b + 7), slice(t, t + 3), slice(t + 3, t + 7)),
            *(slice(bd, bd + 6), slice(td, td + 6)),
        )
        # the floating obstacles' bodies and free-joint addresses; the robot's root bodies (children
        # of the world) without them, whose subtrees the momentum sums (with none: the world's subtree)
        self.obstacle_bodies = np.array([m.body(name).id for name in self._floating_names], dtype=int)
        self.obstacle_qpos = np.array([m.jnt_qposadr[m.body_jntadr[b]] for b in self.obstacle_bodies], dtype=int)
        self.obstacle_dof = np.array([m.jnt_dofadr[m.body_jntadr[b]] for b in self.obstacle_bodies], dtype=int)
        roots = [b for b in range(1, m.nbody) if m.body_parentid[b] == 0 and b not in self.obstacle_bodies]
        self._roots = np.array(roots, dtype=int)
        self.total_mass = float(m.body_subtreemass[0] if not self.obstacles else m.body_subtreemass[self._roots].sum())

    def _weld(self, arm: str, ee: int, grasp: int) -> int:
        """The equality named '<arm>/grasp' (the generated MJCF's), else the weld between the two sites."""
        m = self.model
        e = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_EQUALITY, f"{arm}/grasp")
        if e >= 0:
            return e
        for e in range(m.neq):
            if m.eq_type[e] == mujoco.mjtEq.mjEQ_WELD and m.eq_objtype[e] == mujoco.mjtObj.mjOBJ_SITE:
                if {int(m.eq_obj1id[e]), int(m.eq_obj2id[e])} == {ee, grasp}:
                    return e
        raise ModelError(
            f"{self.model_path.name}: no weld for arm {arm!r}: an equality named '{arm}/grasp', or "
            f'<weld site1="{arm}/ee" site2="target/grasp_{arm}"/>'
        )

    @property
    def model_hash(self) -> str:
        """sha256 of the robot MJCF text (first 16 hex digits)."""
        path = self.model_path
        if path.name == SCENE_FILE:
            path = path.parent / ROBOT_FILE
        return hashlib.sha256(path.read_bytes()).hexdigest()[:16]

    # ------------------------------------------------------------------ state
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
        """Place the system: base pose, joint angles [rad], target pose; at rest unless the
        joint rates [rad/s] and base and target twists (inertial frame) are given, in which
        case the servos are also set to hold those rates."""
        d = self.data
        mujoco.mj_resetData(self.model, d)
        d.qpos[self.base_qpos : self.base_qpos + 3] = base_pos
        d.qpos[self.base_qpos + 3 : self.base_qpos + 7] = base_quat
        d.qpos[self.joint_qpos] = theta
        d.qpos[self.target_qpos : self.target_qpos + 3] = target_pos
        d.qpos[self.target_qpos + 3 : self.target_qpos + 7] = target_quat
        d.ctrl[:] = 0.0
        self._jump = 0.0
        if thetadot is not None:
            Rb, Rt = quat_to_mat(np.asarray(base_quat, float)), quat_to_mat(np.asarray(target_quat, float))
            base_twist, target_twist = np.asarray(base_twist, float), np.asarray(target_twist, float)
            d.qvel[self.base_dof : self.base_dof + 3] = base_twist[:3]
            d.qvel[self.base_dof + 3 : self.base_dof + 6] = Rb.T @ base_twist[3:]  # inertial -> body
            d.qvel[self.joint_dof] = thetadot
            d.qvel[self.target_dof : self.target_dof + 3] = target_twist[:3]
            d.qvel[self.target_dof + 3 : self.target_dof + 6] = Rt.T @ target_twist[3:]
            d.ctrl[self.actuators] = thetadot
            if self.model.na:  # servo command filters start settled on the initial rates
                d.act[self.model.actuator_actadr[self.actuators]] = thetadot
        for ob, dof in zip(self.obstacles, self.obstacle_dof):  # at their initial pose (qpos0), drifting
            R = quat_to_mat(np.asarray(ob.quat, float))
            d.qvel[dof : dof + 3] = ob.velocity
            d.qvel[dof + 3 : dof + 6] = R.T @ np.asarray(ob.angular_velocity, float)  # inertial -> body
        mujoco.mj_forward(self.model, d)

    def command(self, thetadot_cmd: np.ndarray) -> None:
        """Set the joint-rate servo set-points [rad/s] (the change sizes the next step's refinement)."""
        ctrl = self.data.ctrl
        jump = float(np.abs(np.asarray(thetadot_cmd, float) - ctrl[self.actuators]).max())
        self._jump = max(self._jump, jump)
        ctrl[self.actuators] = thetadot_cmd

    def step(self, n: int = 1, refine: bool | None = None) -> str | None:
        """Advance n steps of the model's timestep (each split after a command jump unless
        `refine`, default refine_after_jumps, is False: module docstring), then refresh the
        derived quantities that are read (state(), momentum(), weld_violation(), the records' body
        poses): positions, centre-of-mass frames and velocities, bit for bit what mj_forward gives
        them; the accelerations and constraint forces stay those mj_step left (of the state before
        its last step; nothing reads them, and the next mj_step recomputes them: tests/sim/test_plant.py).

        Returns None, or the cause when MuJoCo found the state unstable (it then resets the
        data on its own, which must not pass for a valid state).
        """
        m, d = self.model, self.data
        k = refinement(self._jump) if (self.refine_after_jumps if refine is None else refine) else 1
        self._jump = 0.0
        bad = d.warning[_BADQACC]
        before = bad.number
        t0 = float(d.time)
        m.opt.timestep = self.timestep / k
        try:
            mujoco.mj_step(m, d, n * k)
        finally:
            m.opt.timestep = self.timestep
        self.steps_taken += n * k
        if k > 1:
            self.refined_periods += 1
            self.max_refinement = max(self.max_refinement, k)
        if bad.number != before:
            return f"MuJoCo found the accelerations non-finite or huge after t = {t0:.4f} s (simulation diverged)"
        mujoco.mj_kinematics(m, d)  # a fifth of mj_forward's cost (10 us on the paper robot)
        mujoco.mj_comPos(m, d)
        mujoco.mj_comVel(m, d)
        return None

    def state(self) -> PlantState:
        d = self.data
        qp, qv = d.qpos, d.qvel
        bp, bq, tp, tq, bv, tv = self._state_slices
        bv, tv = qv[bv].copy(), qv[tv].copy()  # their angular parts turned in place below
        Rb, Rt = quat_to_mat(qp[bq]), quat_to_mat(qp[tq])
        bv[3:] = Rb @ bv[3:]  # body -> inertial angular velocity
        tv[3:] = Rt @ tv[3:]
        return PlantState(
            time=float(d.time),
            base_pos=qp[bp].copy(),
            base_quat=qp[bq].copy(),
            base_twist=bv,
            theta=qp[self.joint_qpos],  # an index array: a copy already
            thetadot=qv[self.joint_dof],
            target_pos=qp[tp].copy(),
            target_quat=qp[tq].copy(),
            target_twist=tv,
            base_R=Rb,
            target_R=Rt,
        )

    def momentum(self) -> tuple[np.ndarray, np.ndarray]:
        """Total [P; L] (6,) of the robot and its target, L about their centre of mass, and that
        centre [m] (a floating obstacle's own momentum is not theirs: no contact joins them)."""
        m, d = self.model, self.data
        mujoco.mj_subtreeVel(m, d)
        if not self.obstacles:
            P = self.total_mass * d.subtree_linvel[0]
            return np.concatenate([P, d.subtree_angmom[0]]), d.subtree_com[0].copy()
        r = self._roots
        mass = m.body_subtreemass[r]
        com = mass @ d.subtree_com[r] / self.total_mass
        v = d.subtree_linvel[r]
        P = mass @ v
        # each subtree's angular momentum about its own centre, moved to the common centre
        L = d.subtree_angmom[r].sum(axis=0) + np.sum(mass[:, None] * np.cross(d.subtree_com[r] - com, v), axis=0)
        return np.concatenate([P, L]), com

    def obstacle_state(self) -> tuple[np.ndarray, np.ndarray]:
        """The floating obstacles' poses (k, 7) [m; w, x, y, z] and twists (k, 6) [m/s, rad/s; inertial
        frame], copied out of the plant (for the controller's own geometry model)."""
        d = self.data
        qpos = np.array([d.qpos[a : a + 7] for a in self.obstacle_qpos]).reshape(-1, 7)
        twist = np.zeros((len(self.obstacle_dof), 6))
        for k, a in enumerate(self.obstacle_dof):
            twist[k, :3] = d.qvel[a : a + 3]
            twist[k, 3:] = quat_to_mat(qpos[k, 3:]) @ d.qvel[a + 3 : a + 6]  # body -> inertial
        return qpos, twist

    def weld_violation(self) -> tuple[float, float]:
        """Largest end-effector-to-grasp-site error over the welds: position [m], rotation [rad]."""
        d = self.data
        a = len(self._ee_rows)
        p, R = d.site_xpos[self._weld_rows], d.site_xmat[self._weld_rows].reshape(2, a, 3, 3)
        w = rotation_vectors(R[1] @ np.swapaxes(R[0], 1, 2))  # rotation carrying each ee onto its grasp site
        # every row's length at once, as np.linalg.norm(axis=1) computes it (sqrt of the row sums of
        # squares), then the largest position error and the largest rotation
        errs = np.concatenate([p[:a] - p[a:], w])
        pos, rot = np.sqrt(np.add.reduce(errs * errs, axis=1)).reshape(2, a).max(axis=1).tolist()
        return pos, rot
