"""Pseudoinverse baseline (Whitney 1969): thetadot = J^+ (G^T xdot_t^d + Lambda e).

Minimum-norm joint rates that meet the closed-chain equality; joint-rate limits are not
enforced (the paper's baseline does not), violations are counted by the run summary.
"""

from __future__ import annotations

import numpy as np

from .task import Command, TaskModel, TaskTerms

__all__ = ["PseudoinverseController"]


class PseudoinverseController:
    name = "pi"
    needs_gradient = False

    def __init__(self, task: TaskModel):
        self.task = task

    def __call__(self, terms: TaskTerms) -> Command:
        thetadot = self.task.pinv(terms) @ terms.rhs
        return Command(thetadot=thetadot, status="pinv", equality_miss=_miss(terms, thetadot))


def _miss(terms: TaskTerms, thetadot: np.ndarray) -> float:
    """|J thetadot - rhs| outside what a free target rotation may absorb."""
    r = terms.J @ thetadot - terms.rhs
    if terms.free_rotation:
        r = TaskModel._project_free_rotation(terms) @ r
    return float(np.linalg.norm(r))
