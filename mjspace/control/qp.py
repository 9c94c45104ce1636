"""A controller solved as a QP: Eq. 22 exactly whenever its constraints allow, else the relaxed problem.

Two problems, each stacked from the pieces by a :class:`QPBuilder` and solved by its own
backend workspace (so each warm-starts from its own last solution):

    Eq. 22    the pieces as they are: for today's composition min 1/2 thetadot^T W thetadot
              - alpha grad^T thetadot s.t. M thetadot = c (the closed-chain equality, no
              slack), |thetadot| <= thetadot_max
    relaxed   each piece's relaxed() variant: min 1/2 |s|^2 + mu/2 thetadot^T W thetadot s.t.
              M_t thetadot - s = c_t, M_n thetadot = c_n, |thetadot| <= thetadot_max

(:mod:`.pieces.closed_chain` has the rows.) Eq. 22's solution is the command whenever Eq. 22
has one ("solved"). The relaxed problem's solution is the command ("relaxed") only where
Eq. 22 is proven infeasible: by the backend's own verdict, or by a Farkas certificate from
the relaxed problem's multipliers (:mod:`.farkas`). After a relaxed step the relaxed problem
is solved first, and Eq. 22 is attempted only if its certificate fails, so a step costs one
solve except where feasibility changes (measured 1.000-1.011 solves per step on the paper's
runs). If Eq. 22 stops without a verdict (iteration cap, failure) the relaxed solution is
commanded and the stop is counted. If neither problem gives a solution, the command is the
minimum-norm rates scaled into the rate limits ("fallback"), so a run never crashes on a
solver.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from ..errors import ConfigError
from .farkas import Supports, farkas_margin
from .pieces import Piece
from .pieces.closed_chain import MISS
from .problem import QPBuilder, QPProblem
from .solvers import DaqpSolver, OsqpSolver, Solution
from .task import Command, TaskModel, TaskTerms

__all__ = ["QPController", "EQ22", "RELAXED"]

EQ22, RELAXED = "eq22", "relaxed"  # the two problems' names in QPController.last_solves

Backend = DaqpSolver | OsqpSolver


class QPController:
    """pieces + a QP backend per problem (Eq. 22, relaxed) -> a joint-rate command per step."""

    def __init__(
        self, task: TaskModel, pieces: Sequence[Piece], backend: Backend, relaxed_backend: Backend, name: str = "qp"
    ):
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
        self.task_piece: Any = tasks[0]  # has residual(terms, thetadot) (ClosedChainTask)
        self.needs_gradient = any(p.needs_gradient for p in self.pieces)
        self.backend, self.relaxed_backend = backend, relaxed_backend
        n = task.chain.n
        self.builder = QPBuilder(self.pieces, n)
        relaxed = [r for r in (p.relaxed() for p in self.pieces) if r is not None]
        self.relaxed_builder = QPBuilder(relaxed, n)
        self._miss = self.relaxed_builder.layout.var[MISS]  # the relaxed problem's miss columns
        self._supports: Supports | None = None  # the Farkas check's support sums: numpy's (farkas.support_sums) ...
        if task.fast is not None:  # ... or, with the compiled evaluator (numba imported already), compiled
            from . import compiled_supports

            compiled_supports.warm_up()
            self._supports = compiled_supports.support_sums
        self._last = "solved"  # the last step's status
        self.last_qp: QPProblem | None = None  # the last Eq. 22 problem built, for inspection
        self.last_solves: list[tuple[str, Solution]] = []  # the last step's solver calls, in order

    def problem(self, terms: TaskTerms) -> QPProblem:
        """Eq. 22 as this controller builds it for `terms`."""
        return self.builder(terms)

    def relaxed_problem(self, terms: TaskTerms) -> QPProblem:
        """The relaxed problem for `terms` (variables: thetadot, then the task's miss s)."""
        return self.relaxed_builder(terms)

    def proves_infeasible(self, relaxed: QPProblem, sol: Solution) -> bool:
        """Whether the relaxed solution's multipliers prove Eq. 22 infeasible (its miss columns fixed at 0)."""
        assert sol.y_eq is not None and sol.y_in is not None
        return farkas_margin(relaxed, sol.y_eq, sol.y_in, drop=self._miss, supports=self._supports) > 0.0

    def _solve(self, which: str, terms: TaskTerms) -> tuple[QPProblem, Solution]:
        if which == EQ22:
            qp = self.last_qp = self.builder(terms)
            sol = self.backend.solve(qp)
        else:
            qp = self.relaxed_builder(terms)
            sol = self.relaxed_backend.solve(qp)
        self.last_solves.append((which, sol))
        return qp, sol

    def __call__(self, terms: TaskTerms) -> Command:
        self.last_solves = []
        x, status, relaxed, qp = None, "fallback", None, None
        if self._last == "relaxed":  # most likely still infeasible: try to prove it with one solve
            qp, relaxed = self._solve(RELAXED, terms)
            if relaxed.status == "solved" and self.proves_infeasible(qp, relaxed):
                x, status = relaxed.x, "relaxed"
        if x is None:
            qp, exact = self._solve(EQ22, terms)
            if exact.status == "solved":
                x, status = exact.x, "solved"
            else:  # infeasible, or no verdict (capped, failed): the relaxed problem's command
                if relaxed is None:
                    qp, relaxed = self._solve(RELAXED, terms)
                if relaxed.status == "solved":
                    x, status = relaxed.x, "relaxed"
        self._last = status
        if x is None or qp is None:
            # Never crash: fall back to the minimum-norm rates scaled into the limits.
            thetadot = self.task.pinv(terms) @ terms.rhs
            peak = np.max(np.abs(thetadot) / self.task.rate_limit)
            if peak > 1.0:
                thetadot = thetadot / peak
        else:  # solver tolerance may overshoot a bound by ~eps
            n, lb, ub = qp.n, qp.lb, qp.ub
            if qp.nv != n or x.shape[0] != n:  # (Eq. 22's x of today's pieces is the joint rates: no slices)
                x, lb, ub = x[:n], lb[:n], ub[:n]
            thetadot = np.maximum(x, lb)
            np.minimum(thetadot, ub, out=thetadot)
        slack, miss = self.task_piece.residual(terms, thetadot)
        calls = self.last_solves
        if len(calls) == 1:  # the usual step: one solve (the general lines below, unrolled)
            ((which, sol),) = calls
            st, it = sol.status, sol.iterations
            capped, failed, described = int(st == "capped"), int(st == "failed"), f"{which} {st} {it}"
        else:
            verdicts = [s.status for _, s in calls]
            it, capped, failed = (
                sum([s.iterations for _, s in calls]),
                verdicts.count("capped"),
                verdicts.count("failed"),
            )
            described = ", ".join([f"{w} {s.status} {s.iterations}" for w, s in calls])
        return Command(
            thetadot=thetadot,
            status=status,
            iterations=it,
            equality_miss=miss,
            relaxed=status != "solved",
            slack=slack,
            solves=len(calls),
            capped=capped,
            failed=failed,
            calls=described,
        )
