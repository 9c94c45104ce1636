"""The joint-rate regularisation (Eq. 22a): 1/2 thetadot^T W thetadot, W = diag(1 / thetadot_max)
[s/rad], the weighting of the manipulability matrix (Eq. 11). It keeps the QP strictly convex."""

from __future__ import annotations

from typing import TYPE_CHECKING

from .base import THETADOT, Piece, register

if TYPE_CHECKING:
    from ..problem import QPProblem
    from ..task import TaskTerms

__all__ = ["Regularisation"]


@register
class Regularisation(Piece):
    name = "regularisation"
    regularises = True

    def contribute(self, terms: TaskTerms, qp: QPProblem) -> None:
        qp.add_cost(THETADOT, P_diag=self.task.w_diag)
