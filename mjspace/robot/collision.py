"""The packaged robots' collision shapes: what the controller's geometry model checks (issue 15).

Each link is a capsule of radius LINK_RADIUS along the offset to the next joint (the last link
along its d back to the wrist), the base its box and a capsule along each arm's mount offset
(joint 1's d, out to the shoulder), the target its box: the shapes the generated MJCF draws as
the links' and bodies' visuals (mjspace.sim.mjcf writes the same segments; a test holds the two
equal). Links with no offset (a joint at the same place as the next) have none.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from .schema import ArmDescription, BodyDescription, CollisionShape, Joint, RobotDescription

__all__ = ["LINK_RADIUS", "with_link_capsules", "link_segment", "mount_segment"]

LINK_RADIUS = 0.05  # [m] the links' capsules (the MJCF's link_visual class)


def link_segment(arm: ArmDescription, i: int) -> tuple[np.ndarray, np.ndarray]:
    """Ends (2 x (3,)) [m] of link i's segment in its joint frame: to the next joint's origin, or for
    the last link from -d along its axis back to its origin."""
    if i + 1 < arm.n_joints:
        nxt = arm.joints[i + 1]
        return np.zeros(3), nxt.translation + nxt.rotation @ np.array([0.0, 0.0, nxt.d])
    return np.array([0.0, 0.0, -arm.joints[i].d]), np.zeros(3)


def mount_segment(arm: ArmDescription) -> tuple[np.ndarray, np.ndarray]:
    """Ends [m] of an arm's mount offset in the base frame: joint 1's translation to its origin."""
    j0 = arm.joints[0]
    return j0.translation.copy(), j0.translation + j0.rotation @ np.array([0.0, 0.0, j0.d])


def _mjcf_number(x: float) -> float:
    """x as the generated MJCF writes it (15 significant digits, mjspace.sim.mjcf): the shapes are
    then the drawn ones bit for bit, and so are every run's clearance figures."""
    return 0.0 if abs(x) < 1e-13 else float(f"{float(x):.15g}")


def _capsule(a: np.ndarray, b: np.ndarray, radius: float) -> CollisionShape:
    return CollisionShape("capsule", (radius,), fromto=tuple(_mjcf_number(x) for x in np.r_[a, b]))


def _box(body: BodyDescription) -> CollisionShape:
    return CollisionShape("box", tuple(_mjcf_number(x) for x in body.size))


def with_link_capsules(robot: RobotDescription, radius: float = LINK_RADIUS) -> RobotDescription:
    """`robot` with the collision shapes of the module docstring (its dynamics unchanged). Needs body
    frames = joint frames (the packaged robots')."""
    arms = []
    for arm in robot.arms:
        joints: list[Joint] = []
        for i, joint in enumerate(arm.joints):
            if joint.body_pose is not None:
                raise ValueError(f"{joint.name}: link capsules need the body frame = the joint frame")
            a, b = link_segment(arm, i)
            shapes = (_capsule(a, b, radius),) if np.linalg.norm(b - a) > 1e-9 else ()
            joints.append(dataclasses.replace(joint, collision=shapes))
        arms.append(dataclasses.replace(arm, joints=tuple(joints)))
    mounts = tuple(_capsule(*mount_segment(arm), radius) for arm in robot.arms)
    base = dataclasses.replace(robot.base, collision=(_box(robot.base), *mounts))
    target = dataclasses.replace(robot.target, collision=(_box(robot.target),))
    return dataclasses.replace(robot, base=base, arms=tuple(arms), target=target)
