"""The joint-rate regularisation (Eq. 22a): 1/2 thetadot^T W thetadot, W = diag(1 / thetadot_max)
[s/rad], the weighting of the manipulability matrix (Eq. 11). It keeps the QP strictly convex.

In the relaxed problem (Eq. 22 infeasible) it is damped to mu/2 thetadot^T W thetadot, mu =
``relax_damping``: the task's miss comes first, and the damping keeps that problem strictly
convex in the rates (measured: mu = 1e-6 made OSQP and DAQP differ by 1e-5 rad/s, p99)."""

from __future__ import annotations

import copy
from typing import TYPE_CHECKING

import numpy as np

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
        self._damped: tuple[np.ndarray, np.ndarray] | None = None  # (w_diag, scale * w_diag)

    def contribute(self, terms: TaskTerms, qp: QPProblem) -> None:
        w = self.task.w_diag
        if self.scale != 1.0:  # the damped weights, made once for the task's weights (the same product each step)
            if self._damped is None or self._damped[0] is not w:
                self._damped = (w, self.scale * w)
            w = self._damped[1]
        qp.add_cost(THETADOT, P_diag=w)

    def relaxed(self) -> Regularisation:
        damped = copy.copy(self)
        damped.scale = float(self.task.settings.relax_damping)
        return damped
