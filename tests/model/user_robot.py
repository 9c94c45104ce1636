"""A robot a user might bring: two different arms (6 and 7 DOF) with non-DH offsets, written as MJCF.

Nothing here comes from mjspace's robot data: body offsets and orientations (Euler angles),
joint axes off the body z axis, joint positions off the body origin, a non-zero joint
reference angle, drive armature on two joints, inertials off the body frames (pos + quat, one fullinertia), an end-effector
site with its own offset and rotation, a base and a target whose centres of mass are off
their frames. The joint-rate servo gains are set the way mjspace sets its own (apparent joint
inertia / 10 ms at the grasp), in a second pass over the file.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

_ARM_A = [  # body pos, euler, joint axis, joint pos, mass, inertial pos, diaginertia
    ("0.6 0.5 0.1", "0 0 0.3", "0 0 1", "0 0 0.02", 3.0, "0 0 0.05", "0.01 0.01 0.008"),
    ("0 0.05 0.1", "0.2 0 0", "0 1 0", "0 0 0", 6.0, "0.35 0 0", "0.01 0.25 0.25"),
    ("0.7 0 0.02", "0.1 0 0", "0 1 0", "0.01 0 0", 4.0, "0.3 0.01 0", "0.008 0.12 0.12"),
    ("0.6 0.03 0", "0 0.15 0", "1 0 0", "0 0 0", 2.0, "0.05 0 0", "0.004 0.005 0.005"),
    ("0.1 0 0", "0 0 0", "0 1 0", "0 0.01 0", 1.5, "0.04 0 0", "0.003 0.003 0.003"),
    ("0.08 0 0.01", "0 0 -0.2", "1 0 0", "0 0 0", 1.0, "0.03 0 0", "0.002 0.002 0.002"),
]
_ARM_B = [
    ("0.6 -0.5 -0.1", "0 0 -0.25", "0 0 1", "0 0 0", 2.5, "0 0 0.04", "0.009 0.009 0.007"),
    ("0 -0.04 0.12", "-0.1 0 0.05", "0 0.6 0.8", "0 0 0.01", 5.0, "0.32 0 0", "0.01 0.2 0.2"),
    ("0.65 0 0", "0 0.05 0", "0 1 0", "0 0 0", 3.5, "0.28 0 0.01", "0.007 0.1 0.1"),
    ("0.3 0.01 0", "0 0 0.2", "0.8 0 0.6", "0 0 0", 1.5, "0.12 0 0", "0.003 0.01 0.01"),
    ("0.25 -0.02 0.01", "0 0 0.1", "1 0 0", "0.02 0 0", 2.0, "0.06 0 0", "0.004 0.006 0.006"),
    ("0.09 0 0", "0.3 0 0", "0 0 1", "0 0 0", 1.2, "0.03 0 0.01", "0.002 0.003 0.003"),
    ("0.07 0.01 0", "0 0 0", "1 0 0", "0 0 0", 0.8, "0.03 0 0", "0.0015 0.0015 0.0015"),
]
EE_SITE = {"a": ('pos="0.06 0 0.01"', 'euler="0.1 0 0"'), "b": ('pos="0.05 0 0"', 'euler="0 0.05 0"')}
GRASP = {"a": "-0.4 0.35 0", "b": "-0.4 -0.35 0"}
TARGET_POS = (2.0, 0.0, 0.0)  # [m] a target pose both arms reach with the base at the origin


def _arm(name: str, rows, kv: dict[str, float]) -> tuple[list[str], list[str]]:
    body, act = [], []
    ind = "    "
    for i, (pos, euler, axis, jpos, mass, ipos, dinert) in enumerate(rows):
        j = f"{name}/j{i + 1}"
        ref = ' ref="0.2"' if (name, i) == ("b", 2) else ""
        ref += {("a", 1): ' armature="0.3"', ("b", 3): ' armature="0.05"'}.get((name, i), "")
        body.append(f'{ind}<body name="{name}/l{i + 1}" pos="{pos}" euler="{euler}">')
        if (name, i) == ("a", 1):  # one full inertia matrix, off-diagonal terms and all
            body.append(f'{ind}  <inertial pos="{ipos}" mass="{mass}" fullinertia="0.01 0.25 0.25 0.001 -0.002 0.0005"/>')
        else:
            body.append(f'{ind}  <inertial pos="{ipos}" quat="0.98 0.1 0.1 0.1" mass="{mass}" diaginertia="{dinert}"/>')
        body.append(f'{ind}  <joint name="{j}" type="hinge" axis="{axis}" pos="{jpos}"{ref}/>')
        body.append(f'{ind}  <geom type="capsule" fromto="0 0 0 0.1 0 0" size="0.03"/>')
        act.append(f'    <velocity name="{j}" joint="{j}" kv="{kv.get(j, 1.0):.6g}"/>')
        ind += "  "
    a, b = EE_SITE[name]
    body.append(f'{ind}<site name="{name}/ee" {a} {b}/>')
    for _ in rows:
        ind = ind[:-2]
        body.append(f"{ind}</body>")
    return body, act


def user_robot_xml(kv: dict[str, float] | None = None, theta=None) -> str:
    """The MJCF text; kv: servo gain per joint name [N m s/rad]; theta: joint angles of the 'grasp' keyframe [rad]."""
    kv = kv or {}
    key = []
    if theta is not None:
        qpos = [0, 0, 0, 1, 0, 0, 0, *theta, *TARGET_POS, 1, 0, 0, 0]
        key = ["  <keyframe>", f'    <key name="grasp" qpos="{" ".join(f"{x:.17g}" for x in qpos)}"/>', "  </keyframe>"]
    body_a, act_a = _arm("a", _ARM_A, kv)
    body_b, act_b = _arm("b", _ARM_B, kv)
    return "\n".join([
        '<mujoco model="user_two_6dof">',
        '  <compiler angle="radian" inertiafromgeom="false"/>',
        '  <option timestep="0.00005" integrator="RK4" gravity="0 0 0"><flag contact="disable"/></option>',
        '  <default><geom contype="0" conaffinity="0"/>',
        '    <equality solref="0.001 1" solimp="0.9999 0.9999 0.001"/></default>',
        "  <worldbody>",
        '    <body name="base"><freejoint name="base"/>',
        '      <inertial pos="0.05 -0.02 0.03" quat="0.99 0 0.1 0" mass="300" diaginertia="90 200 210"/>',
        '      <geom type="box" size="0.6 0.5 0.5"/>',
        *body_a, *body_b,
        "    </body>",
        f'    <body name="target" pos="{TARGET_POS[0]} {TARGET_POS[1]} {TARGET_POS[2]}"><freejoint name="target"/>',
        '      <inertial pos="0.02 0.01 -0.03" quat="0.95 0 0 0.31" mass="60" diaginertia="4 6 7"/>',
        '      <geom type="box" size="0.4 0.35 0.2"/>',
        f'      <site name="target/grasp_a" pos="{GRASP["a"]}"/>',
        f'      <site name="target/grasp_b" pos="{GRASP["b"]}" euler="0.05 0 0"/>',
        "    </body>",
        "  </worldbody>",
        '  <equality><weld site1="a/ee" site2="target/grasp_a"/><weld site1="b/ee" site2="target/grasp_b"/></equality>',
        "  <actuator>", *act_a, *act_b, "  </actuator>",
        *key,
        "</mujoco>",
    ]) + "\n"


def write_user_robot(directory: Path) -> Path:
    """Write the robot with servo gains kv_j = I_j / 10 ms at the grasp of TARGET_POS; return its path."""
    from mjspace.model.ik import grasp_configuration
    from mjspace.model.kinematics import ChainModel
    from mjspace.sim.mjcf import servo_gains
    from mjspace.sim.mjcf_reader import read_robot

    directory.mkdir(parents=True, exist_ok=True)
    path = directory / "user_robot.xml"
    path.write_text(user_robot_xml())
    robot = read_robot(path)
    theta, _ = grasp_configuration(ChainModel(robot), TARGET_POS)
    kv = servo_gains(robot, theta, 0.01)
    path.write_text(user_robot_xml(dict(zip(robot.joint_names(), np.asarray(kv).tolist())), theta))
    return path
