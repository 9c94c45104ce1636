"""The manipulability objective (Eq. 22a): - alpha grad m . thetadot, with grad m the index's
total rate gradient (Eq. 21, base coupling included) from the task terms. Left out of the
relaxed problem (Eq. 22 infeasible): there the rate limits pin the rates and the task's miss
comes first."""

from __future__ import annotations

from typing import TYPE_CHECKING

from .base import THETADOT, Piece, register

if TYPE_CHECKING:
    from ..problem import QPProblem
    from ..task import TaskModel, TaskTerms

__all__ = ["ManipulabilityObjective"]


@register
class ManipulabilityObjective(Piece):
    name = "manipulability"
    needs_gradient = True

    def __init__(self, task: TaskModel):
        super().__init__(task)
        self.alpha = float(task.settings.alpha)  # [-], >= 0

    def contribute(self, terms: TaskTerms, qp: QPProblem) -> None:
        if terms.grad is not None:  # the run's last step asks for no command, and no gradient
            qp.add_cost(THETADOT, q=(-self.alpha) * terms.grad)

    def relaxed(self) -> None:
        return None
