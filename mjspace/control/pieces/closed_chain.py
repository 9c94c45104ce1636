"""The closed-chain task (Eq. 22b) as hard equality rows, and its relaxed variant.

Rows. With G the grasp matrix at the goal attitude and U_n (6N x 6N-6) an orthonormal basis
of the end-effector twists no target twist explains (internal motions), T = [(G G^T)^-1 G;
U_n^T] is invertible, so the closed-chain equality J thetadot = rhs (rhs = G^T xdot_t^d +
Lambda e) is the same as M thetadot = c with M = T J, c = T rhs: six target-twist rows (the
twist the end-effector motion gives the target) over 6N - 6 internal rows. Position-only
tracking (``free_rotation``) keeps the three linear target rows only: the target's rotation
is free. In these rows every weight of the problem is of order 1 (well scaled for ADMM).

- ``closed_chain``: M thetadot = c, no slack: the paper's Eq. 22 exactly.
- its :meth:`~ClosedChainTask.relaxed` variant, for states where the rate limits cannot meet
  the equality: M_t thetadot - s = c_t, M_n thetadot = c_n, cost 1/2 |s|^2. The target's twist
  misses the commanded one by s (least squares: the achievable target twist nearest to the
  commanded feed-forward plus feedback twist) while the internal motion stays exact, so both
  end effectors agree on one rigid target and the command never fights the welds.

For the closed-form solver the equality is met exactly (damped near singularities).
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from .base import THETADOT, Piece, register

if TYPE_CHECKING:
    from ..problem import QPProblem
    from ..task import TaskModel, TaskTerms

__all__ = ["ClosedChainTask", "RelaxedClosedChain", "ClosedChainRows", "internal_basis", "MISS"]

MISS = "s"  # the relaxed variant's variable block: the target twist's miss (nt,) [m/s, rad/s]


def internal_basis(G: np.ndarray) -> np.ndarray:
    """Orthonormal basis (6N, 6N - 6) of the end-effector twists orthogonal to range(G^T)."""
    Q, _ = np.linalg.qr(G.T, mode="complete")
    return Q[:, G.shape[0] :]


class ClosedChainRows:
    """T (rows x 6N) for one grasp matrix G: target-twist rows (six, or the three linear) over internal rows."""

    def __init__(self, G: np.ndarray, free_rotation: bool):
        self.U_n = internal_basis(G)  # (6N, 6N - 6) internal end-effector motions
        self.G_left = np.linalg.solve(G @ G.T, G)  # (6, 6N): end-effector twists -> the target twist they imply
        self.nt = 3 if free_rotation else 6
        self.T = np.vstack([self.G_left[: self.nt], self.U_n.T])
        self.G, self.free_rotation = G, free_rotation

    def target_slack(self, residual: np.ndarray) -> np.ndarray:
        """s (6,) with residual = G^T s + U_n s_n, residual = J thetadot - rhs (angular part 0 when free)."""
        s = self.G_left @ residual
        if self.free_rotation:
            s[3:] = 0.0
        return s

    def miss(self, residual: np.ndarray) -> float:
        """|J thetadot - rhs| with the free target rotation's share taken out (the equality's own norm)."""
        if self.free_rotation:
            residual = residual - self.G[3:].T @ (self.G_left[3:] @ residual)
        return math.sqrt(float(residual @ residual))


@register
class ClosedChainTask(Piece):
    name = "closed_chain"
    is_task = True

    def __init__(self, task: TaskModel):
        super().__init__(task)
        N = task.eval.N
        self.free_rotation = task.free_rotation  # fixed for the run, like the row count
        self.nt = 3 if self.free_rotation else 6  # target-twist rows
        self.m = self.nt + 6 * N - 6  # equality rows
        self._rows: ClosedChainRows | None = None

    def rows(self) -> tuple[int, int]:
        return self.m, 0

    def closed_chain_rows(self, terms: TaskTerms) -> ClosedChainRows:
        """T for this step's grasp matrix, remade only when the goal attitude changes (the free rotation is
        the task model's, as terms.free_rotation)."""
        r, G = self._rows, terms.G
        if r is None or not (G is r.G or np.array_equal(G, r.G)):
            r = self._rows = ClosedChainRows(G, self.free_rotation)
        return r

    def contribute(self, terms: TaskTerms, qp: QPProblem) -> None:
        T = self.closed_chain_rows(terms).T
        rows = qp.layout.eq[self.name]
        qp.A_eq[rows, qp.layout.var[THETADOT]] = T @ terms.J
        qp.b_eq[rows] = T @ terms.rhs

    def relaxed(self) -> RelaxedClosedChain:
        return RelaxedClosedChain(self)

    def residual(self, terms: TaskTerms, thetadot: np.ndarray) -> tuple[np.ndarray, float]:
        """(target-twist miss s (6,), equality miss |J thetadot - rhs| outside a free rotation) of a command."""
        r = self.closed_chain_rows(terms)
        res = terms.J @ thetadot - terms.rhs
        return r.target_slack(res), r.miss(res)


class RelaxedClosedChain(Piece):
    """The task's rows with the target twist's miss s as variables: M_t thetadot - s = c_t, M_n thetadot = c_n,
    cost 1/2 |s|^2. Shares the rows (and their cache) of the exact piece it relaxes."""

    name = "closed_chain"

    def __init__(self, exact: ClosedChainTask):
        super().__init__(exact.task)
        self.exact = exact

    def variables(self) -> dict[str, int]:
        return {MISS: self.exact.nt}

    def rows(self) -> tuple[int, int]:
        return self.exact.rows()

    def contribute(self, terms: TaskTerms, qp: QPProblem) -> None:
        T = self.exact.closed_chain_rows(terms).T
        rows, var, nt = qp.layout.eq[self.name], qp.layout.var, self.exact.nt
        qp.A_eq[rows, var[THETADOT]] = T @ terms.J
        qp.b_eq[rows] = T @ terms.rhs
        s = var[MISS]
        qp.A_eq[rows.start : rows.start + nt, s] = -np.eye(nt)
        qp.add_cost(MISS, P_diag=np.ones(nt))

    def relaxed(self) -> RelaxedClosedChain:
        return self
