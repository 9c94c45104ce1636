"""Gradient projection baseline (Liegeois 1977): the pseudoinverse solution plus
k (I - J^+ J) grad m, the index's rate gradient projected onto the self-motion null space.

Joint-rate limits are not enforced (as in the paper's baseline); violations are counted.
"""

from __future__ import annotations

import numpy as np

from .pseudoinverse import _miss
from .task import Command, TaskModel, TaskTerms

__all__ = ["GradientProjectionController"]


class GradientProjectionController:
    name = "gp"
    needs_gradient = True

    def __init__(self, task: TaskModel):
        self.task = task
        self.gain = float(task.settings.gp_gain)

    def __call__(self, terms: TaskTerms) -> Command:
        Jp = self.task.pinv(terms)
        J = terms.J
        null = np.eye(J.shape[1]) - Jp @ J
        thetadot = Jp @ terms.rhs + self.gain * (null @ terms.grad)
        return Command(thetadot=thetadot, status="pinv", equality_miss=_miss(terms, thetadot))
