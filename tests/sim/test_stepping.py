"""The plant's stepping: drive armature in the model and the analysis, and the step refined
after large command jumps (tested against MuJoCo at a ten times finer step)."""

from __future__ import annotations

import xml.etree.ElementTree as ET

import mujoco
import numpy as np

from mjspace.robot.description import DRIVE_ARMATURE, paper_robot
from mjspace.scenario.toml_io import load_scenario
from mjspace.sim.factory import build_simulation
from mjspace.sim.mjcf import MJCF_DIR, ROBOT_FILE
from mjspace.sim.plant import COMMAND_JUMP_REF, refinement


def test_every_joint_carries_the_drive_armature():
    root = ET.parse(MJCF_DIR / ROBOT_FILE).getroot()
    names = paper_robot().joint_names()
    arm = {j.get("name"): float(j.get("armature", 0)) for j in root.iter("joint") if j.get("name") in names}
    assert arm == {n: DRIVE_ARMATURE for n in names}


def test_refinement_rule():
    assert refinement(0.0) == 1 and refinement(COMMAND_JUMP_REF) == 1
    assert refinement(16 * COMMAND_JUMP_REF) == 2 and refinement(17 * COMMAND_JUMP_REF) == 3
    assert refinement(81 * COMMAND_JUMP_REF) == 3


def _after_jump(refine: bool, timestep: float | None = None) -> np.ndarray:
    """qvel one control period after a 2 rad/s step on both elbows' (joints 4) commands."""
    sim = build_simulation(load_scenario("circle"))
    sim.reset()
    plant = sim.plant
    if timestep is not None:
        plant.timestep = timestep
    cmd = plant.data.ctrl[plant.actuators].copy()
    cmd[[3, 10]] += 2.0  # [rad/s]
    plant.command(cmd)
    assert plant.step(int(round(0.01 / plant.timestep)), refine=refine) is None
    return plant.data.qvel.copy()


def test_refinement_follows_a_command_jump_as_a_finer_step_does():
    # refinement(2.0) = 3: the period runs at h / 3, so RK4's error falls by about 3^4 = 81
    coarse, refined = _after_jump(refine=False), _after_jump(refine=True)
    fine = _after_jump(refine=False, timestep=5e-5)  # ten times finer than the model's step
    err_coarse, err_refined = np.abs(coarse - fine).max(), np.abs(refined - fine).max()
    # measured: 2.5e-6 and 2.6e-8 rad/s (or m/s)
    assert err_refined < err_coarse / 30, (err_coarse, err_refined)


def test_armature_leaves_the_momentum_alone():
    """MuJoCo's armature adds inertia on the joint diagonal only: a free joint's rows, hence
    the momentum the bodies carry, are those of the links (what the analytical model says)."""
    sim = build_simulation(load_scenario("circle"))
    m = sim.plant.model
    d = mujoco.MjData(m)
    mujoco.mj_resetDataKeyframe(m, d, 0)
    mujoco.mj_forward(m, d)
    M = np.zeros((m.nv, m.nv))
    mujoco.mj_fullM(m, d, M)
    j = sim.plant.joint_dof
    m2 = mujoco.MjModel.from_xml_path(str(sim.plant.model_path))
    m2.dof_armature[:] = 0.0
    d2 = mujoco.MjData(m2)
    mujoco.mj_resetDataKeyframe(m2, d2, 0)
    mujoco.mj_forward(m2, d2)
    M2 = np.zeros((m.nv, m.nv))
    mujoco.mj_fullM(m2, d2, M2)
    diff = M - M2
    assert np.allclose(np.diag(diff)[j], DRIVE_ARMATURE, rtol=0, atol=1e-12)
    diff[j, j] -= DRIVE_ARMATURE
    assert np.abs(diff).max() < 1e-12
