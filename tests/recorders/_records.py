"""Step records from the real MuJoCo model, for the recorder tests (no mocks).

The plant fields come from MjData after stepping the packaged scene.xml from its "grasp" keyframe
with small joint-rate commands (one record per 10 ms control period, the MJCF's own timestep); the analytical fields (manipulability matrix, model
momentum, predicted base twist) are plausible arrays derived from the plant values.
"""

from __future__ import annotations

import sys
from functools import cache
from pathlib import Path

import mujoco
import numpy as np

ROOT = Path(__file__).resolve().parents[2]
if str(ROOT) not in sys.path:  # mjspace is not installed in the venv; run from the checkout
    sys.path.insert(0, str(ROOT))

from mjspace.model.lie import quat_to_mat  # noqa: E402
from mjspace.recorders.record import RunContext, StepRecord  # noqa: E402

SCENE_XML = ROOT / "mjspace" / "robot" / "mjcf" / "scene.xml"
ROBOT_XML = ROOT / "mjspace" / "robot" / "mjcf" / "space_robot.xml"
CONTROL_PERIOD = 0.01  # [s]
RATE_LIMIT = 0.5  # [rad/s]

SCENARIO_TOML = """name = "recorder-test"
description = "records from the real model, stepped with small commands"

[trajectory]
kind = "hold"
duration = 1.0
"""


@cache
def model() -> mujoco.MjModel:
    return mujoco.MjModel.from_xml_path(str(SCENE_XML))


def joint_names(m: mujoco.MjModel) -> list[str]:
    return [mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_JOINT, j) for j in range(m.njnt)
            if m.jnt_type[j] == mujoco.mjtJoint.mjJNT_HINGE]


def make_context(out_dir: Path, run_name: str = "test-run", reference: bool = True) -> RunContext:
    m = model()
    names = joint_names(m)
    ref = None
    if reference:
        s = np.linspace(0.0, 2 * np.pi, 64)
        ref = np.stack([1.7 + 0.3 * np.cos(s), 0.3 * np.sin(s), np.zeros_like(s)], axis=1)
    return RunContext(
        out_dir=Path(out_dir), model=m, mjcf_xml=ROBOT_XML.read_text(), scenario_toml=SCENARIO_TOML,
        metadata={"run_name": run_name, "mujoco": mujoco.__version__, "integrator": "RK4"},
        joint_names=names, rate_limit=np.full(len(names), RATE_LIMIT), reference_path=ref,
    )


def _free(m, d, name):
    j = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, name)
    qa, va = m.jnt_qposadr[j], m.jnt_dofadr[j]
    pos, quat = d.qpos[qa : qa + 3].copy(), d.qpos[qa + 3 : qa + 7].copy()
    R = quat_to_mat(quat)
    twist = np.concatenate([d.qvel[va : va + 3], R @ d.qvel[va + 3 : va + 6]])  # angular to inertial
    return pos, quat, twist


def make_records(n: int, substeps: int | None = None, seed: int = 0) -> list[StepRecord]:
    """n consecutive control steps of the real plant, CONTROL_PERIOD apart (substeps mj_steps each)."""
    m = model()
    if substeps is None:
        substeps = max(1, round(CONTROL_PERIOD / m.opt.timestep))
    d = mujoco.MjData(m)
    mujoco.mj_resetDataKeyframe(m, d, 0)
    mujoco.mj_forward(m, d)
    rng = np.random.default_rng(seed)
    names = joint_names(m)
    hinge = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, j) for j in names]
    qa = np.array([m.jnt_qposadr[j] for j in hinge])
    va = np.array([m.jnt_dofadr[j] for j in hinge])
    A = rng.normal(size=(len(names), 6))
    M0 = A.T @ A + 0.5 * np.eye(6)  # SPD, full rank
    mass = float(np.sum(m.body_mass))
    out = []
    for k in range(n):
        cmd = 0.05 * np.sin(0.5 * k * CONTROL_PERIOD + np.arange(len(names)))
        mujoco.mj_subtreeVel(m, d)
        base_pos, base_quat, base_twist = _free(m, d, "base")
        tpos, tquat, ttwist = _free(m, d, "target")
        P = mass * d.subtree_linvel[0].copy()
        L = d.subtree_angmom[0].copy()
        h = np.concatenate([P, L])
        M = M0 * (1.0 + 0.1 * np.sin(0.3 * k))
        out.append(StepRecord(
            step=k, time=float(d.time), qpos=d.qpos.copy(), qvel=d.qvel.copy(),
            body_pos=d.xpos.copy(), body_quat=d.xquat.copy(),
            base_pos=base_pos, base_quat=base_quat, base_twist=base_twist,
            theta=d.qpos[qa].copy(), thetadot=d.qvel[va].copy(),
            target_pos=tpos, target_quat=tquat, target_twist=ttwist,
            target_pos_des=np.array([2.5, 0.0, 0.0]), target_quat_des=np.array([1.0, 0.0, 0.0, 0.0]),
            target_twist_des=np.zeros(6), command=cmd, controller="qp", solver_status="solved",
            solver_iterations=int(5 + k % 3), equality_miss=1e-9 * (k + 1), relaxed=False, damping=0.0,
            control_time=1e-4, mw=float(np.linalg.det(M) ** -0.5), ms=float(1.0 / np.sqrt(M[0, 0])),
            manip_matrix=M, track_err_pos=float(np.linalg.norm(tpos - [2.5, 0.0, 0.0])),
            track_err_rot=1e-4 * k, weld_err_pos=1e-6, weld_err_rot=1e-6,
            momentum_plant=h, momentum_model=h + 1e-6 * rng.normal(size=6),
            base_twist_pred=base_twist + 1e-5 * rng.normal(size=6), extra={"sigma_min": 0.1},
            base_rotation=float(2 * np.arccos(min(1.0, abs(base_quat[0])))),  # the base starts at identity
            clearance_min=0.2 - 1e-3 * k, clearance_pair="left/link4 - target", joint_range_margin=1.0 - 1e-3 * k,
        ))
        d.ctrl[:] = cmd
        mujoco.mj_step(m, d, substeps)
        mujoco.mj_forward(m, d)
    return out
