"""The packaged robots as data: Table 1 of Xu, Luo & Wang, and two robots built from its arm.

Everything else (the MJCF in ``mjspace/robot/mjcf/``, the analytical model, the scenarios) is derived
from these descriptions (:mod:`mjspace.robot.schema`):

- ``paper``: Table 1's dual-arm robot, as the paper gives it;
- ``three_arm``: the paper's left arm mounted three times, 120 degrees apart about the
  base's x axis, grasping the target at three points 120 degrees apart about its x axis
  (the paper's left grasp frame turned by 0, 120 and 240 degrees);
- ``single_arm``: the paper's left arm alone holding the target at the left grasp frame
  (the classic free-floating case of Umetani and Yoshida's generalized Jacobian).

Units: SI throughout (m, kg, kg m^2), angles in radians.

Modified (Craig) DH, per joint i:
    T_{i-1,i} = RotX(alpha_{i-1}) TransX(a_{i-1}) RotZ(theta_i + offset_i) TransZ(d_i)
Frame 0 of every arm is the base frame. The end-effector frame is frame 7 (Table 1 gives
no tool offset beyond d_7 = 0.084 m).

Choices the paper leaves open, made here:
- Link centres of mass. Links 2 and 4 are slender rods: sqrt(12 I / m) gives 1.44 m and
  1.32 m, matching the 1.450 m and 1.290 m offsets d_3 and d_5 that they span, and their
  small inertia is about the rod's axis. Their centres of mass sit at the midpoint of the
  offset, i.e. at half the origin of frame i+1 expressed in frame i. The other links are
  short; their centres of mass are at their frame origins.
- Link 1 inertia. Table 1's (0.0041, 0.0041, 0.0096) breaks the triangle inequality
  (0.0041 + 0.0041 < 0.0096): no rigid body has it. We keep Izz = 0.0096 (about the joint
  axis, the one that matters for joint 1's own motion) and raise Ixx = Iyy to 0.0050,
  a solid cylinder of 3 kg with radius 0.080 m and height 0.028 m. The smallest legal
  value would be 0.0048 (an infinitely thin disk).
- Inertias are principal and expressed in the link's DH frame; the base frame and target
  frame are at their centres of mass.
- Joint drives. Table 1 gives none; every joint carries the rotor inertia of a geared drive
  reflected to the joint, J_rotor N^2 = 0.7 kg m^2: the output inertia of a Harmonic Drive
  FHA-17C actuator at 1:100 (catalogue: 0.7 kg m^2; 0.2 at 1:50, 1.9 at 1:160; the larger
  FHA-25C at 1:100: 3.4). It is physical, and it keeps the servos from making a stiff mode of
  a small link inertia (README, "The plant"). The rotor's own angular momentum, 1/N of this,
  is left out, as in the usual reduced model of a geared joint: the drive then adds to the
  joint-space inertia and not to the system's momentum, in MuJoCo (joint armature) and in
  the analytical model alike.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from .collision import with_link_capsules
from .schema import ArmDescription, BodyDescription, Joint, RobotDescription, principal_inertial

__all__ = [
    "DHRow",
    "dh_arm",
    "paper_robot",
    "three_arm_robot",
    "ring_robot",
    "single_arm_robot",
    "packaged_robot",
    "ROBOT_NAMES",
    "LINK1_INERTIA_TABLE1",
]

LINK1_INERTIA_TABLE1 = (0.0041, 0.0041, 0.0096)  # as printed; not a rigid body
LINK1_INERTIA = (0.0050, 0.0050, 0.0096)  # our physical correction (see module docstring)
DRIVE_ARMATURE = 0.7  # [kg m^2] reflected rotor inertia of every joint drive (see module docstring)


@dataclass(frozen=True)
class DHRow:
    """One modified-DH row: alpha_{i-1} [rad], a_{i-1} [m], d_i [m], offset_i [rad]."""

    alpha: float
    a: float
    d: float
    offset: float = 0.0


def _rot_x_from(ca: float, sa: float) -> np.ndarray:
    R = np.zeros((3, 3))
    R[0, 0] = 1.0
    R[1, 1], R[1, 2] = ca, -sa
    R[2, 1], R[2, 2] = sa, ca
    return R


def dh_arm(
    name: str,
    dh: tuple[DHRow, ...],
    links: list,
    grasp: np.ndarray,
    armature: tuple[float, ...] = (),
    ranges: tuple[tuple[float, float], ...] = (),
) -> ArmDescription:
    """An arm from modified-DH rows: rotation = RotX(alpha), translation = (a, 0, 0), then d and offset.

    links: one (mass [kg], principal inertia (3,) [kg m^2], com (3,) [m]) per joint, in its DH frame.
    armature: the drives' reflected rotor inertia [kg m^2], one per joint (empty: none).
    ranges: each joint's (lower, upper) angle [rad] (empty: none).
    """
    alphas = np.array([r.alpha for r in dh])
    ca, sa = np.cos(alphas), np.sin(alphas)
    arm_j = tuple(armature) or (0.0,) * len(dh)
    rng = tuple(ranges) or ((-np.inf, np.inf),) * len(dh)
    joints = tuple(
        Joint(
            name=f"{name}/joint{i + 1}",
            rotation=_rot_x_from(float(ca[i]), float(sa[i])),
            translation=np.array([r.a, 0.0, 0.0]),
            d=float(r.d),
            offset=float(r.offset),
            link=principal_inertial(m, I, c),
            body=f"{name}/link{i + 1}",
            armature=float(arm_j[i]),
            range=(float(rng[i][0]), float(rng[i][1])),
        )
        for i, (r, (m, I, c)) in enumerate(zip(dh, links))
    )
    return ArmDescription(name=name, joints=joints, grasp=np.asarray(grasp, dtype=float))


def _rod_com(next_row: DHRow) -> tuple[float, float, float]:
    """Midpoint between frame i's origin and frame i+1's origin, in frame i [m].

    The origin of frame i+1 in frame i is RotX(alpha_i) (a_i, 0, d_{i+1}), independent of
    theta_{i+1}, so the rod's centre is fixed in the link frame.
    """
    ca, sa = np.cos(next_row.alpha), np.sin(next_row.alpha)
    p = np.array([next_row.a, -sa * next_row.d, ca * next_row.d])
    x, y, z = (float(v) for v in 0.5 * p)
    return x, y, z


def _table1_arm(name: str, sign: float, grasp: np.ndarray, mount: float = 0.0) -> ArmDescription:
    """One arm of Table 1. sign = +1 for the left arm, -1 for the right (alpha's sign flips);
    mount [rad] turns the whole arm about the base's x axis (it adds to alpha_0)."""
    deg = np.pi / 180.0
    alphas = np.array([-90, -90, 90, 90, 90, -90, 90]) * deg * sign
    alphas[0] += mount
    a = [0.8, 0, 0, 0, 0, 0, 0]
    d = [0.856, 0.168, 1.450, 0.168, 1.290, 0.168, 0.084]
    offsets = np.array([0, 0, 0, 0, -90, -90, 0]) * deg  # not mirrored: the paper gives one offset row for both arms
    dh = tuple(DHRow(float(al), float(aa), float(dd), float(off)) for al, aa, dd, off in zip(alphas, a, d, offsets))
    masses = [3, 8, 2, 6, 2, 2, 4]
    inertias = [
        LINK1_INERTIA,
        (1.3824, 0.0256, 1.3824),
        (0.0047, 0.0064, 0.0047),
        (0.8712, 0.0192, 0.8712),
        (0.0047, 0.0064, 0.0047),
        (0.0047, 0.0047, 0.0064),
        (0.0645, 0.0645, 0.0128),
    ]
    coms = [(0.0, 0.0, 0.0)] * 7
    coms[1] = _rod_com(dh[2])  # link 2 spans d_3 = 1.450 m
    coms[3] = _rod_com(dh[4])  # link 4 spans d_5 = 1.290 m
    links = [(float(m), tuple(map(float, I)), c) for m, I, c in zip(masses, inertias, coms)]
    return dh_arm(name, dh, links, grasp, armature=(DRIVE_ARMATURE,) * 7, ranges=(JOINT_RANGE,) * 7)


# Joint ranges [rad]: Table 1 gives none. Every joint gets +-270 deg, the range of the joints of
# the ISS's SSRMS (Canadarm2), a 7-DOF space arm of this kind. The paper's own runs stay
# inside with the QP (circle: |theta| <= 3.71 rad) and leave it with the pseudoinverse and
# gradient projection (circle: joint 2 to -5.94 / -5.99 rad): the summary reports it, and the
# joint_limits piece keeps it. The plant does not enforce it (no hard stops).
JOINT_RANGE = (-1.5 * np.pi, 1.5 * np.pi)

# Grasp frames tTe1, tTe2 of the paper (Sec. 4).
GRASP_LEFT = np.array([[0, 0, 1, -0.5], [0, 1, 0, 0.4], [-1, 0, 0, 0], [0, 0, 0, 1]], dtype=float)
GRASP_RIGHT = np.array([[0, 0, 1, -0.5], [0, -1, 0, -0.4], [1, 0, 0, 0], [0, 0, 0, 1]], dtype=float)
BASE_INERTIA = (128.0, 340.0, 340.0)
TARGET_INERTIA = (10.0, 20.0, 20.0)


BASE_BOX = (0.85, 0.796, 0.6)  # [m] half extents of the visual base (paper_robot)


def _paper_base() -> BodyDescription:
    # The visual base is a box that fits the robot (its inertia stays Table 1's): the paper
    # robot's shoulders (0.8, +-0.856, 0) m sit on its side faces (the joint-1 drives, 0.06 m
    # either side of the shoulder along the axis, just outside), 0.05 m behind its front face.
    # The uniform box of Table 1's inertia (2.88 x 1.39 x 1.39 m) swallowed both shoulders and
    # the target's path on the circle (issue 15).
    return BodyDescription("base", principal_inertial(400.0, BASE_INERTIA), BASE_BOX)


def _paper_target(size) -> BodyDescription:
    return BodyDescription("target", principal_inertial(100.0, TARGET_INERTIA), size)


def paper_robot() -> RobotDescription:
    """The dual-arm space robot of Table 1: 400 kg base, two 7-DOF arms, 100 kg target; collision
    shapes: the links' capsules and the bodies' boxes (mjspace.robot.collision)."""
    return with_link_capsules(
        RobotDescription(
            name="paper",
            base=_paper_base(),
            arms=(
                _table1_arm("left", +1.0, GRASP_LEFT),
                _table1_arm("right", -1.0, GRASP_RIGHT),
            ),
            # The visual target spans the grasp points (x = -0.5, y = +-0.4); its physics is Table 1's.
            target=_paper_target((0.5, 0.4, 0.3)),
            source="mjspace.robot.paper_robot (Table 1)",
        )
    )


def _turn_x(T: np.ndarray, angle: float) -> np.ndarray:
    """RotX(angle) T: a frame turned about the x axis of the frame it is given in."""
    c, s = np.cos(angle), np.sin(angle)
    R = np.eye(4)
    R[1:3, 1:3] = [[c, -s], [s, c]]
    return R @ T


def ring_robot(n_arms: int, name: str | None = None) -> RobotDescription:
    """Table 1's left arm n_arms times, mounted 360/n_arms deg apart about the base's x axis, holding
    the 100 kg target at the left grasp frame turned by the same angles about the target's x axis
    (three_arm is ring_robot(3); the others serve the benchmark's scaling in the number of arms)."""
    turns = [2.0 * np.pi * k / n_arms for k in range(n_arms)]
    return with_link_capsules(
        RobotDescription(
            name=name or f"ring{n_arms}",
            base=_paper_base(),
            arms=tuple(
                _table1_arm(f"arm{k + 1}", +1.0, _turn_x(GRASP_LEFT, phi), mount=phi) for k, phi in enumerate(turns)
            ),
            target=_paper_target((0.5, 0.4, 0.4)),
            source=f"mjspace.robot.ring_robot({n_arms})",
        )
    )


def three_arm_robot() -> RobotDescription:
    """Table 1's left arm three times, mounted 120 deg apart about the base's x axis, holding the
    100 kg target at the left grasp frame turned by 0, 120 and 240 deg about the target's x axis."""
    return dataclasses.replace(ring_robot(3, "three_arm"), source="mjspace.robot.three_arm_robot")


def single_arm_robot() -> RobotDescription:
    """Table 1's base and left arm alone, holding the 100 kg target at the left grasp frame."""
    return with_link_capsules(
        RobotDescription(
            name="single_arm",
            base=_paper_base(),
            arms=(_table1_arm("arm", +1.0, GRASP_LEFT),),
            target=_paper_target((0.5, 0.4, 0.3)),
            source="mjspace.robot.single_arm_robot",
        )
    )


ROBOT_NAMES = ("paper", "three_arm", "single_arm")


def packaged_robot(name: str) -> RobotDescription:
    """A packaged robot by name (one of ROBOT_NAMES)."""
    makers = {"paper": paper_robot, "three_arm": three_arm_robot, "single_arm": single_arm_robot}
    if name not in makers:
        raise ValueError(f"unknown robot {name!r} (valid: {', '.join(ROBOT_NAMES)})")
    return makers[name]()
