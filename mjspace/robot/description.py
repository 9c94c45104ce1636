"""The robot as data: Table 1 of Xu, Luo & Wang, in one place.

Everything else (the MJCF in ``mjspace/robot/mjcf/``, the analytical model, the scenarios) is derived
from :func:`paper_robot`. The model is general in the number of arms: an arm is a list of
modified-DH rows, link inertials and a grasp frame, so a third arm is a data change.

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

from dataclasses import dataclass, field

import numpy as np

__all__ = ["DHRow", "Link", "Arm", "Body", "Robot", "paper_robot", "LINK1_INERTIA_TABLE1"]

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


@dataclass(frozen=True)
class Link:
    """Inertial of one link in its own DH frame: mass [kg], principal inertia [kg m^2], com [m]."""

    mass: float
    inertia: tuple[float, float, float]
    com: tuple[float, float, float] = (0.0, 0.0, 0.0)


@dataclass(frozen=True)
class Body:
    """A rigid body with its frame at its centre of mass: mass [kg], principal inertia [kg m^2]."""

    mass: float
    inertia: tuple[float, float, float]
    size: tuple[float, float, float]  # half extents of the visual box [m]; no physics meaning


@dataclass(frozen=True)
class Arm:
    """One arm: name prefix, DH rows (one per joint), links, and its grasp frame on the target.

    grasp: 4x4 transform tTe of the end-effector frame in the target frame.
    armature: per joint, the drive's rotor inertia reflected to the joint [kg m^2] (empty: none).
    """

    name: str
    dh: tuple[DHRow, ...]
    links: tuple[Link, ...]
    grasp: np.ndarray = field(compare=False)
    armature: tuple[float, ...] = ()

    @property
    def n_joints(self) -> int:
        return len(self.dh)


@dataclass(frozen=True)
class Robot:
    """The whole system: free-floating base, arms, and the jointly held target."""

    base: Body
    arms: tuple[Arm, ...]
    target: Body

    @property
    def n_joints(self) -> int:
        return sum(a.n_joints for a in self.arms)

    @property
    def joint_slices(self) -> list[slice]:
        """Where each arm's joints sit in the stacked joint vector (left arm first)."""
        out, k = [], 0
        for a in self.arms:
            out.append(slice(k, k + a.n_joints))
            k += a.n_joints
        return out

    @property
    def total_mass(self) -> float:
        return self.base.mass + self.target.mass + sum(l.mass for a in self.arms for l in a.links)

    @property
    def joint_armature(self) -> np.ndarray:
        """(n,) reflected drive inertia of every joint [kg m^2], arms stacked."""
        return np.concatenate([np.broadcast_to(np.asarray(a.armature or 0.0, float), (a.n_joints,)) for a in self.arms])

    def joint_names(self) -> list[str]:
        return [f"{a.name}/joint{j + 1}" for a in self.arms for j in range(a.n_joints)]


def _rod_com(next_row: DHRow) -> tuple[float, float, float]:
    """Midpoint between frame i's origin and frame i+1's origin, in frame i [m].

    The origin of frame i+1 in frame i is RotX(alpha_i) (a_i, 0, d_{i+1}), independent of
    theta_{i+1}, so the rod's centre is fixed in the link frame.
    """
    ca, sa = np.cos(next_row.alpha), np.sin(next_row.alpha)
    p = np.array([next_row.a, -sa * next_row.d, ca * next_row.d])
    x, y, z = (float(v) for v in 0.5 * p)
    return x, y, z


def _table1_arm(name: str, sign: float, grasp: np.ndarray) -> Arm:
    """One arm of Table 1. sign = +1 for the left arm, -1 for the right (alpha's sign flips)."""
    deg = np.pi / 180.0
    alphas = np.array([-90, -90, 90, 90, 90, -90, 90]) * deg * sign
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
    links = tuple(Link(float(m), (float(I[0]), float(I[1]), float(I[2])), c) for m, I, c in zip(masses, inertias, coms))
    return Arm(name=name, dh=dh, links=links, grasp=np.asarray(grasp, dtype=float), armature=(DRIVE_ARMATURE,) * 7)


# Grasp frames tTe1, tTe2 of the paper (Sec. 4).
GRASP_LEFT = np.array([[0, 0, 1, -0.5], [0, 1, 0, 0.4], [-1, 0, 0, 0], [0, 0, 0, 1]], dtype=float)
GRASP_RIGHT = np.array([[0, 0, 1, -0.5], [0, -1, 0, -0.4], [1, 0, 0, 0], [0, 0, 0, 1]], dtype=float)


BASE_BOX = (0.85, 0.796, 0.6)  # [m] half extents of the visual base (paper_robot)


def paper_robot() -> Robot:
    """The dual-arm space robot of Table 1: 400 kg base, two 7-DOF arms, 100 kg target."""
    base_inertia = (128.0, 340.0, 340.0)
    target_inertia = (10.0, 20.0, 20.0)
    return Robot(
        # The visual base is a box that fits the robot (its inertia stays Table 1's): the
        # shoulders (0.8, +-0.856, 0) m sit on its side faces (the joint-1 drives, 0.06 m
        # either side of the shoulder along the axis, just outside), 0.05 m behind its front
        # face. The uniform box of Table 1's inertia (2.88 x 1.39 x 1.39 m) swallowed both
        # shoulders and the target's path on the circle (issue 15).
        base=Body(400.0, base_inertia, BASE_BOX),
        arms=(
            _table1_arm("left", +1.0, GRASP_LEFT),
            _table1_arm("right", -1.0, GRASP_RIGHT),
        ),
        # The visual target spans the grasp points (x = -0.5, y = +-0.4); its physics is Table 1's.
        target=Body(100.0, target_inertia, (0.5, 0.4, 0.3)),
    )
