"""The joint-rate regularisation (Eq. 22a): 1/2 thetadot^T W thetadot, W = diag(1 / thetadot_max)
[s/rad], the weighting of the manipulability matrix (Eq. 11). It keeps the QP strictly convex.

In the relaxed problem (Eq. 22 infeasible) it is damped to mu/2 thetadot^T W thetadot, mu =
``relax_damping``: the task's miss comes first, and the damping keeps that problem strictly
convex in the rates (measured: mu = 1e-6 made OSQP and DAQP differ by 1e-5 rad/s, p99)."""

from __future__ import annotations

import copy
from typing import TYPE_CHECKING

from .base import THETADOT, Piece, register

if TYPE_CHECKING:
    from ..problem import QPProblem
    from ..task import TaskModel, TaskTerms

__all__ = ["Regularisation"]


@register
class Regularisation(Piece):
    name = "regularisation"
    regularises = True

    def __init__(self, task: TaskModel):
        super().__init__(task)
        self.scale = 1.0  # [-]: 1 in Eq. 22, relax_damping in the relaxed problem

    def contribute(self, terms: TaskTerms, qp: QPProblem) -> None:
        qp.add_cost(THETADOT, P_diag=self.task.w_diag if self.scale == 1.0 else self.scale * self.task.w_diag)

    def relaxed(self) -> Regularisation:
        damped = copy.copy(self)
        damped.scale = float(self.task.settings.relax_damping)
        return damped
