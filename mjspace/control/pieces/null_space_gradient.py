"""Gradient projection (Liegeois 1977): k (I - J^+ J) grad m, the index's rate gradient moved
into the task's null space, with k = `gp_gain`. A closed-form piece: the pseudoinverse
solver adds it to the minimum-norm rates; it has no QP form."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from .base import Piece, register

if TYPE_CHECKING:
    from ..task import TaskModel, TaskTerms

__all__ = ["NullSpaceGradient"]


@register
class NullSpaceGradient(Piece):
    name = "null_space_gradient"
    needs_gradient = True

    def __init__(self, task: TaskModel):
        super().__init__(task)
        self.gain = float(task.settings.gp_gain)  # k [-], >= 0

    def null_space_term(self, terms: TaskTerms, null: np.ndarray) -> np.ndarray:
        return self.gain * (null @ terms.grad)
