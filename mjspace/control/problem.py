"""The velocity-level QP as dense named arrays, and the builder that stacks the pieces into it.

Variables x = [thetadot (n), then each piece's own variables in piece order]:

    min  1/2 x^T diag(P_diag) x + q^T x
    s.t. A_eq x = b_eq                      (equality rows, in piece order)
         l_in <= A_in x <= u_in             (inequality rows, in piece order)
         lb <= x <= ub                      (bounds)

Every piece declares its variables and its row counts once; each step it writes its part
for the current state (:mod:`mjspace.control.pieces`). The shapes never change during a
run, so a solver updates its workspace in place (:mod:`mjspace.control.solvers`).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from ..errors import ConfigError
from .pieces.base import Layout, Piece
from .task import TaskTerms

__all__ = ["QPProblem", "QPBuilder"]


class QPProblem:
    """One step's QP, dense, as a test can inspect it before any solver runs."""

    def __init__(self, layout: Layout):
        nv, me, mi = layout.nv, layout.n_eq, layout.n_in
        self.layout = layout
        self.n = layout.n  # joint rates are x[:n]
        self.P_diag = np.zeros(nv)
        self.q = np.zeros(nv)
        self.A_eq = np.zeros((me, nv))
        self.b_eq = np.zeros(me)
        self.A_in = np.zeros((mi, nv))
        self.l_in = np.full(mi, -np.inf)
        self.u_in = np.full(mi, np.inf)
        self.lb = np.full(nv, -np.inf)
        self.ub = np.full(nv, np.inf)
        self._has_P = np.zeros(nv, dtype=bool)  # blocks some piece has costed already
        self._has_q = np.zeros(nv, dtype=bool)

    @property
    def nv(self) -> int:
        return self.P_diag.shape[0]

    def add_cost(self, block: str, P_diag: np.ndarray | None = None, q: np.ndarray | None = None) -> None:
        """Add 1/2 x_b^T diag(P_diag) x_b + q^T x_b for variable block `block`."""
        sl = self.layout.var[block]
        for arr, has, v in ((self.P_diag, self._has_P, P_diag), (self.q, self._has_q, q)):
            if v is not None:
                # the first writer's values are taken as they are (no 0 + v: that turns -0.0 into 0.0)
                arr[sl] = arr[sl] + v if has[sl].any() else v
                has[sl] = True

    def bound(self, block: str, lb: np.ndarray | float, ub: np.ndarray | float) -> None:
        """Intersect the bounds of variable block `block` with [lb, ub]."""
        sl = self.layout.var[block]
        self.lb[sl] = np.maximum(self.lb[sl], lb)
        self.ub[sl] = np.minimum(self.ub[sl], ub)

    def block(self, x: np.ndarray, name: str) -> np.ndarray:
        """The part of a solution vector that is variable block `name`."""
        return x[self.layout.var[name]]


class QPBuilder:
    """Stacks the pieces into one QPProblem per step; the layout is fixed at construction."""

    def __init__(self, pieces: Sequence[Piece], n: int):
        self.pieces = list(pieces)
        self.layout = Layout.of(self.pieces, n)
        for p in self.pieces:
            p.setup(self.layout)
        if not any(p.regularises for p in self.pieces):
            names = ", ".join(p.name for p in self.pieces)
            raise ConfigError(
                "controller.pieces",
                f"[{names}] leaves the QP's Hessian singular in the joint rates",
                "add 'regularisation'",
            )

    def __call__(self, terms: TaskTerms) -> QPProblem:
        qp = QPProblem(self.layout)
        for p in self.pieces:
            p.layout = self.layout  # a piece shared by two problems (a constraint) reads this one's slices
            p.contribute(terms, qp)
        return qp
