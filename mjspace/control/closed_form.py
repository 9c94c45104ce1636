"""A controller solved in closed form: the task's damped pseudoinverse plus null-space terms.

thetadot = J^+ (G^T xdot_t^d + Lambda e) + sum_k term_k((I - J^+ J)), each term from a piece
with a closed form (:meth:`Piece.null_space_term`). Joint-rate limits cannot be imposed this
way: the paper's baselines (pseudoinverse, Whitney 1969; gradient projection, Liegeois 1977)
do not, and the run summary counts the violations.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from ..errors import ConfigError
from .pieces import Piece
from .task import Command, TaskModel, TaskTerms

__all__ = ["ClosedFormController", "equality_miss"]


class ClosedFormController:
    """pieces + the pseudoinverse -> a joint-rate command per step."""

    def __init__(self, task: TaskModel, pieces: Sequence[Piece], name: str):
        self.task = task
        self.name = name
        self.pieces = list(pieces)
        names = [p.name for p in self.pieces]
        if not any(getattr(p, "is_task", False) for p in self.pieces):
            raise ConfigError("controller.pieces", f"no task piece in [{', '.join(names)}]", "add 'closed_chain'")
        self.terms_pieces = [p for p in self.pieces if not getattr(p, "is_task", False)]
        for p in self.terms_pieces:
            if type(p).null_space_term is Piece.null_space_term:
                raise ConfigError(
                    "controller.pieces",
                    f"{p.name!r} has no closed form (pieces: {', '.join(names)})",
                    "a QP method (controller.method = 'qp') for limits and objectives",
                )
        self.needs_gradient = any(p.needs_gradient for p in self.pieces)

    def __call__(self, terms: TaskTerms) -> Command:
        Jp = self.task.pinv(terms)
        if not self.terms_pieces:
            thetadot = Jp @ terms.rhs
        else:
            null = np.eye(terms.J.shape[1]) - Jp @ terms.J
            thetadot = Jp @ terms.rhs
            for p in self.terms_pieces:
                thetadot = thetadot + p.null_space_term(terms, null)
        return Command(thetadot=thetadot, status="pinv", equality_miss=equality_miss(self.task, terms, thetadot))


def equality_miss(task: TaskModel, terms: TaskTerms, thetadot: np.ndarray) -> float:
    """|J thetadot - rhs| outside what a free target rotation may absorb."""
    r = terms.J @ thetadot - terms.rhs
    if terms.free_rotation:
        r = task.free_rotation_projector(terms) @ r
    return float(np.linalg.norm(r))
