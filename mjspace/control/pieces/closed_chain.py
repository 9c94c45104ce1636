"""The closed-chain task (Eq. 22b) with its exact (L1) slacks, so the QP is always solvable.

Adds variables s+, s- (6: the target-twist slack s = s+ - s-) and n+, n- (6N - 6: the
internal-motion slack s_n = n+ - n-) and the equality rows

    J thetadot - G^T (s+ - s-) - U_n (n+ - n-) = G^T xdot_t^d + Lambda e

with cost rho d^T (s+ + s-) + rho_n 1^T (n+ + n-) + 1/2 eps |slacks|^2 and slacks >= 0.
With zero slack this is exactly Eq. 22's equality. As long as rho exceeds the equality's
multipliers the slack is zero; when the rate limits cannot meet the equality the *target*
moves slower or differently than asked and the end effectors still agree on one rigid
target, so the command does not fight the welds. U_n (6N x (6N - 6)) spans the
end-effector motions no target twist explains; s_n, 100 times heavier, only ever absorbs
the correction of a stretched weld. Both penalties must be L1: with a quadratic internal
penalty a large miss was cheaper to put into internal motion than into the target's twist,
and the commands then fought the welds (measured: joint rates 35 % above the limit and
momentum jumps of 1e-6 kg m/s). d = 1, or 0 on the angular components when only the
target's position is tracked (its rotation is free).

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

__all__ = ["ClosedChainTask", "internal_basis", "SLACK_QUAD", "INTERNAL_RATIO"]

SLACK_QUAD = 1.0  # eps: quadratic weight keeping the slack's Hessian positive definite (DAQP)
INTERNAL_RATIO = 100.0  # rho_n / rho


def internal_basis(G: np.ndarray) -> np.ndarray:
    """Orthonormal basis (6N, 6N - 6) of the end-effector twists orthogonal to range(G^T)."""
    Q, _ = np.linalg.qr(G.T, mode="complete")
    return Q[:, G.shape[0] :]


@register
class ClosedChainTask(Piece):
    name = "closed_chain"
    is_task = True

    def __init__(self, task: TaskModel):
        super().__init__(task)
        self.rho = float(task.settings.slack_weight)
        self.m = 6 * task.eval.N  # equality rows
        self.ni = self.m - 6  # internal-motion directions
        self._G: np.ndarray | None = None  # the G the cached columns belong to
        self._free: bool | None = None  # and the free-rotation flag

    def variables(self) -> dict[str, int]:
        return {"s+": 6, "s-": 6, "n+": self.ni, "n-": self.ni}

    def rows(self) -> tuple[int, int]:
        return self.m, 0

    def _columns(self, terms: TaskTerms) -> None:
        """-G^T, G^T, -U_n, U_n and the slack costs, remade only when G or the free rotation changes."""
        G = terms.G
        if self._G is not None and self._free == terms.free_rotation and (G is self._G or np.array_equal(G, self._G)):
            return
        Un = internal_basis(G)
        d = np.ones(6)
        if terms.free_rotation:
            d[3:] = 0.0
        rho_n = INTERNAL_RATIO * self.rho
        self._G, self._free = G, terms.free_rotation
        self._cols = {"s+": -G.T, "s-": G.T, "n+": -Un, "n-": Un}
        self._cost = {
            "s+": self.rho * d,
            "s-": self.rho * d,
            "n+": np.full(self.ni, rho_n),
            "n-": np.full(self.ni, rho_n),
        }

    def contribute(self, terms: TaskTerms, qp: QPProblem) -> None:
        self._columns(terms)
        rows, var = self.layout.eq[self.name], self.layout.var
        qp.A_eq[rows, var[THETADOT]] = terms.J
        qp.b_eq[rows] = terms.rhs
        for block, cols in self._cols.items():
            qp.A_eq[rows, var[block]] = cols
            qp.add_cost(block, P_diag=np.full(cols.shape[1], SLACK_QUAD), q=self._cost[block])
            qp.bound(block, 0.0, np.inf)

    def relaxation(self, x: np.ndarray, qp: QPProblem, terms: TaskTerms) -> tuple[np.ndarray, float]:
        """(target-twist slack s (6,), equality miss |G^T s + U_n s_n|) of a solution x."""
        slack = qp.block(x, "s+") - qp.block(x, "s-")
        s_n = qp.block(x, "n+") - qp.block(x, "n-")
        if terms.free_rotation:
            slack = np.concatenate([slack[:3], np.zeros(3)])
        rows, var = self.layout.eq[self.name], self.layout.var
        r = qp.A_eq[rows, var["s-"]] @ slack + qp.A_eq[rows, var["n-"]] @ s_n  # G^T s + U_n s_n
        return slack, math.sqrt(float(r @ r))
