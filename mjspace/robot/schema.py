"""A robot as data: free-floating base, N serial arms of hinge joints, and the held target.

One description is loaded once (from the packaged robots' data in :mod:`mjspace.robot`, or
from a user's MJCF by :mod:`mjspace.mjcf_reader`) and used by plant, model and controller
alike. The analytical model (kinematics, momentum, manipulability) reads only these
constants; it never calls MuJoCo.

Frames (every vector in SI units: m, kg, kg m^2; angles in radians):

- The base frame is the base body's frame (the free joint's pose); the base's centre of
  mass sits at ``base.inertial.com`` in it.
- Every joint j has a *joint frame* F_j whose z axis is the hinge axis and whose origin lies
  on it. With F_0 the base frame and the arm's joints in order,

      F_j(theta_j) = F_{j-1} [rotation_j, translation_j] RotZ(theta_j + offset_j) TransZ(d_j)

  (modified DH is the special case rotation = RotX(alpha_{j-1}), translation =
  (a_{j-1}, 0, 0)). Link j's inertial is given in F_j. ``body_pose`` is the pose of the
  MuJoCo body frame in F_j (None: the same frame, as in the generated MJCF).
- The end effector is F_last ``tool`` (None: F_last itself); its pose in the target frame
  is ``grasp`` (tTe, 4x4).
- The target frame is the target body's frame; ``target.inertial`` gives its mass, centre
  of mass and inertia in it.
"""

from __future__ import annotations

import hashlib
import math
from dataclasses import dataclass, field, replace

import numpy as np
from numpy.typing import ArrayLike

__all__ = [
    "Inertial",
    "Joint",
    "ArmDescription",
    "BodyDescription",
    "RobotDescription",
    "CollisionShape",
    "principal_inertial",
]


@dataclass(frozen=True, eq=False)
class Inertial:
    """mass [kg], com (3,) [m] and inertia (3, 3) [kg m^2] about the com, both in the body's frame."""

    mass: float
    com: np.ndarray
    inertia: np.ndarray


def principal_inertial(mass: float, inertia: ArrayLike, com: ArrayLike = (0.0, 0.0, 0.0)) -> Inertial:
    """An Inertial from principal moments (3,) or a full symmetric 3x3 matrix [kg m^2]."""
    I = np.asarray(inertia, dtype=float)
    if I.shape == (3,):
        I = np.diag(I)
    return Inertial(float(mass), np.asarray(com, dtype=float), I)


@dataclass(frozen=True)
class CollisionShape:
    """One convex collision shape of a body, in the body's MuJoCo frame: what the controller's
    geometry model (mjspace.control.clearance) checks distances on; no physics.

    kind: "sphere" | "capsule" | "box"; size: MuJoCo's (sphere: radius; capsule: radius and
    half-length along its z; box: half extents) [m]; pos [m] and quat [w, x, y, z] its frame; or,
    for a capsule, fromto (6,) [m]: the ends of its segment (then pos, quat and the half-length
    are MuJoCo's own from it)."""

    kind: str
    size: tuple[float, ...]
    pos: tuple[float, float, float] = (0.0, 0.0, 0.0)
    quat: tuple[float, float, float, float] = (1.0, 0.0, 0.0, 0.0)
    fromto: tuple[float, ...] | None = None


@dataclass(frozen=True, eq=False)
class Joint:
    """One hinge and the link it moves (see the module docstring for the frame convention)."""

    name: str
    rotation: np.ndarray  # (3, 3): F_{j-1} -> the joint frame before the joint turns
    translation: np.ndarray  # (3,) [m], in F_{j-1}
    d: float  # [m] translation along the joint axis after the rotation
    offset: float  # [rad] added to the joint angle
    link: Inertial  # the link this joint moves, in F_j
    body: str = ""  # MuJoCo body name of the link
    actuator: str = ""  # MuJoCo name of the joint-rate actuator ("" = the joint's name)
    body_pose: np.ndarray | None = None  # (4, 4) MuJoCo body frame in F_j; None: identical
    # [kg m^2] the drive's rotor inertia reflected to the joint (MuJoCo's armature): it adds to the
    # joint-space inertia only, not to the system's momentum (see mjspace.robot.description)
    armature: float = 0.0
    # [rad] the joint angle's range (lower, upper), kept by the joint_limits piece and reported in
    # every run; (-inf, inf): none. The plant does not enforce it (MJCF limited="false").
    range: tuple[float, float] = (-math.inf, math.inf)
    collision: tuple[CollisionShape, ...] = ()  # the link's collision shapes, in its MuJoCo body frame


@dataclass(frozen=True, eq=False)
class ArmDescription:
    """One arm: name prefix, joints root to tip, tool frame and grasp frame tTe on the target."""

    name: str
    joints: tuple[Joint, ...]
    grasp: np.ndarray  # (4, 4) end-effector frame in the target frame
    tool: np.ndarray | None = None  # (4, 4) end effector in the last joint frame; None: identity

    @property
    def n_joints(self) -> int:
        return len(self.joints)


@dataclass(frozen=True, eq=False)
class BodyDescription:
    """The base or the target: its inertial in its own frame, a box for drawing it, and its
    collision shapes."""

    name: str
    inertial: Inertial
    size: tuple[float, float, float] = (0.1, 0.1, 0.1)  # half extents of the visual box [m]; no physics
    collision: tuple[CollisionShape, ...] = ()  # in its MuJoCo body frame

    @property
    def mass(self) -> float:
        return self.inertial.mass


@dataclass(frozen=True, eq=False)
class RobotDescription:
    """The whole system: free-floating base, arms (any number, any lengths), jointly held target."""

    name: str
    base: BodyDescription
    arms: tuple[ArmDescription, ...]
    target: BodyDescription
    source: str = ""  # where the data came from (a packaged robot, or an MJCF path)
    notes: tuple[str, ...] = field(default=())

    @property
    def n_arms(self) -> int:
        return len(self.arms)

    @property
    def n_joints(self) -> int:
        return sum(a.n_joints for a in self.arms)

    @property
    def joint_slices(self) -> list[slice]:
        """Where each arm's joints sit in the stacked joint vector (arms in order)."""
        out, k = [], 0
        for a in self.arms:
            out.append(slice(k, k + a.n_joints))
            k += a.n_joints
        return out

    @property
    def total_mass(self) -> float:
        return self.base.mass + self.target.mass + sum(j.link.mass for a in self.arms for j in a.joints)

    @property
    def joint_armature(self) -> np.ndarray:
        """(n,) reflected drive inertia of every joint [kg m^2], arms stacked."""
        return np.array([j.armature for a in self.arms for j in a.joints], dtype=float)

    def joint_names(self) -> list[str]:
        return [j.name for a in self.arms for j in a.joints]

    def collision_shapes(self) -> list[tuple[str, tuple[CollisionShape, ...]]]:
        """(MuJoCo body name, its collision shapes) of the base, every link (arms in order) and the
        target; empty if the description states none (the controller then checks the MJCF's own
        boxes and capsules)."""
        out = [(self.base.name, self.base.collision)]
        out += [(j.body, j.collision) for a in self.arms for j in a.joints]
        out.append((self.target.name, self.target.collision))
        return out if any(shapes for _, shapes in out) else []

    def fingerprint(self) -> str:
        """sha256 of every name and number of the description but the collision shapes (which only the
        controller's geometry model reads): equal for equal robots (a cache key; the dataclasses
        compare by identity because they hold arrays)."""
        h = hashlib.sha256()

        def put(*xs) -> None:
            for x in xs:
                h.update(np.asarray(x, float).tobytes() if not isinstance(x, str) else x.encode())

        def inertial(i: Inertial) -> None:
            put(i.mass, i.com, i.inertia)

        put(self.name)
        for body in (self.base, self.target):
            put(body.name)
            inertial(body.inertial)
        for arm in self.arms:
            put(arm.name, arm.grasp, np.eye(4) if arm.tool is None else arm.tool)
            for j in arm.joints:
                put(j.name, j.body, j.actuator, j.rotation, j.translation, j.d, j.offset, j.armature)
                put(np.eye(4) if j.body_pose is None else j.body_pose)
                inertial(j.link)
        return h.hexdigest()

    def actuator_names(self) -> list[str]:
        return [j.actuator or j.name for a in self.arms for j in a.joints]

    def with_target(
        self,
        mass: float | None = None,
        inertia: ArrayLike | None = None,
        com: ArrayLike | None = None,
        grasps: dict[str, np.ndarray] | None = None,
    ) -> RobotDescription:
        """A copy with another target mass [kg], inertia (principal (3,) or (3, 3)) [kg m^2],
        centre of mass (3,) [m] or grasp frames {arm name: tTe (4, 4)}; None keeps the value."""
        t = self.target.inertial
        inertial = Inertial(
            t.mass if mass is None else float(mass),
            t.com if com is None else np.asarray(com, float),
            t.inertia if inertia is None else principal_inertial(1.0, inertia).inertia,
        )
        arms = self.arms
        if grasps:
            arms = tuple(replace(a, grasp=np.asarray(grasps[a.name], float)) if a.name in grasps else a for a in arms)
        return replace(self, target=replace(self.target, inertial=inertial), arms=arms)
