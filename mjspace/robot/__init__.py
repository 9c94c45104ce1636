"""The robot description: Table 1 of the paper as data (no model, no MuJoCo)."""

from .description import LINK1_INERTIA_TABLE1, Arm, Body, DHRow, Link, Robot, paper_robot

__all__ = ["DHRow", "Link", "Arm", "Body", "Robot", "paper_robot", "LINK1_INERTIA_TABLE1"]
