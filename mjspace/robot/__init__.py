"""The robot as data: the description every module reads (schema.py) and the packaged robots
(description.py: Table 1 of the paper, and the three-arm and single-arm robots built from its arm).
No model, no MuJoCo."""

from .description import (
    LINK1_INERTIA_TABLE1,
    ROBOT_NAMES,
    DHRow,
    dh_arm,
    packaged_robot,
    paper_robot,
    ring_robot,
    single_arm_robot,
    three_arm_robot,
)
from .schema import ArmDescription, BodyDescription, Inertial, Joint, RobotDescription, principal_inertial

__all__ = [
    "RobotDescription",
    "ArmDescription",
    "BodyDescription",
    "Joint",
    "Inertial",
    "principal_inertial",
    "DHRow",
    "dh_arm",
    "paper_robot",
    "three_arm_robot",
    "single_arm_robot",
    "ring_robot",
    "packaged_robot",
    "ROBOT_NAMES",
    "LINK1_INERTIA_TABLE1",
]
