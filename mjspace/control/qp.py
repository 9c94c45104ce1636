"""A controller solved as a QP: its pieces stacked by :class:`QPBuilder`, a backend solves.

The paper's Eq. 22 is the composition closed_chain + manipulability + rate_limit +
regularisation (:mod:`mjspace.control.compositions`). A step is "relaxed" when the task
piece's equality miss (its slack) exceeds RELAX_TOL; when the backend fails, the command
is the minimum-norm rates scaled into the rate limits ("fallback"), so a run never crashes
on a solver.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from ..errors import ConfigError
from .pieces import Piece
from .problem import QPBuilder, QPProblem
from .solvers import DaqpSolver, OsqpSolver
from .task import Command, TaskModel, TaskTerms

__all__ = ["QPController", "RELAX_TOL"]

RELAX_TOL = 1e-6  # equality miss [m/s, rad/s] above which a step counts as relaxed


class QPController:
    """pieces + a QP backend -> a joint-rate command per step."""

    def __init__(self, task: TaskModel, pieces: Sequence[Piece], backend: DaqpSolver | OsqpSolver, name: str = "qp"):
        self.task = task
        self.name = name
        self.pieces = list(pieces)
        tasks = [p for p in self.pieces if getattr(p, "is_task", False)]
        if len(tasks) != 1:
            raise ConfigError(
                "controller.pieces",
                f"{len(tasks)} task pieces in [{', '.join(p.name for p in self.pieces)}]",
                "exactly one, e.g. 'closed_chain'",
            )
        self.task_piece: Any = tasks[0]  # has relaxation(x, qp, terms) (ClosedChainTask)
        self.needs_gradient = any(p.needs_gradient for p in self.pieces)
        self.backend = backend
        self._build = QPBuilder(self.pieces, task.chain.n)
        self.last_qp: QPProblem | None = None  # the problem of the last step, for inspection

    def problem(self, terms: TaskTerms) -> QPProblem:
        """The QP this controller solves for `terms`."""
        return self._build(terms)

    def __call__(self, terms: TaskTerms) -> Command:
        qp = self.last_qp = self._build(terms)
        x, status, iters = self.backend.solve(qp)
        n = qp.n
        if x is None:
            # Never crash: fall back to the minimum-norm rates scaled into the limits.
            thetadot = self.task.pinv(terms) @ terms.rhs
            peak = np.max(np.abs(thetadot) / self.task.rate_limit)
            if peak > 1.0:
                thetadot = thetadot / peak
            miss = float(np.linalg.norm(terms.J @ thetadot - terms.rhs))
            return Command(thetadot=thetadot, status="fallback", iterations=iters, equality_miss=miss, relaxed=True)
        # solver tolerance may overshoot a bound by ~eps
        thetadot = np.minimum(np.maximum(x[:n], qp.lb[:n]), qp.ub[:n])
        slack, miss = self.task_piece.relaxation(x, qp, terms)
        relaxed = miss > RELAX_TOL
        return Command(
            thetadot=thetadot,
            status="relaxed" if relaxed else "solved",
            iterations=iters,
            equality_miss=miss,
            relaxed=relaxed,
            slack=slack,
        )
