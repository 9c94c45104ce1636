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

    P_diag: np.ndarray
    q: np.ndarray
    A_eq: np.ndarray
    b_eq: np.ndarray
    A_in: np.ndarray
    l_in: np.ndarray
    u_in: np.ndarray
    lb: np.ndarray
    ub: np.ndarray

    def __init__(self, layout: Layout, template: QPProblem | None = None):
        self.layout = layout
        self.n = layout.n  # joint rates are x[:n]
        self.costed: set[tuple[str, str]] = set()  # (array, block) some piece has costed already
        if template is not None:  # the same empty problem, from copies (fewer calls than allocating)
            t = template
            if t.costed:  # the template's constant costs (Piece.constant) count as costed
                self.costed = set(t.costed)
            self.P_diag, self.q, self.A_eq, self.b_eq = t.P_diag.copy(), t.q.copy(), t.A_eq.copy(), t.b_eq.copy()
            if t.l_in.size:
                self.A_in, self.l_in, self.u_in = t.A_in.copy(), t.l_in.copy(), t.u_in.copy()
            else:  # no inequality rows: the template's empty arrays, which hold nothing to write
                self.A_in, self.l_in, self.u_in = t.A_in, t.l_in, t.u_in
            self.lb, self.ub = t.lb.copy(), t.ub.copy()
            return
        nv, me, mi = layout.nv, layout.n_eq, layout.n_in
        self.P_diag = np.zeros(nv)
        self.q = np.zeros(nv)
        self.A_eq = np.zeros((me, nv))
        self.b_eq = np.zeros(me)
        self.A_in = np.zeros((mi, nv))
        self.l_in = np.full(mi, -np.inf)
        self.u_in = np.full(mi, np.inf)
        self.lb = np.full(nv, -np.inf)
        self.ub = np.full(nv, np.inf)

    @property
    def nv(self) -> int:
        return self.P_diag.shape[0]

    def add_cost(self, block: str, P_diag: np.ndarray | None = None, q: np.ndarray | None = None) -> None:
        """Add 1/2 x_b^T diag(P_diag) x_b + q^T x_b for variable block `block`."""
        sl = self.layout.var[block]
        costed = self.costed
        if P_diag is not None:
            self.P_diag[sl] = self.P_diag[sl] + P_diag if ("P", block) in costed else P_diag
            costed.add(("P", block))
        if q is not None:
            # the first writer's values are taken as they are (no 0 + v: that turns -0.0 into 0.0)
            self.q[sl] = self.q[sl] + q if ("q", block) in costed else q
            costed.add(("q", block))

    def bound(self, block: str, lb: np.ndarray | float, ub: np.ndarray | float) -> None:
        """Intersect the bounds of variable block `block` with [lb, ub]."""
        sl = self.layout.var[block]
        lo, hi = self.lb[sl], self.ub[sl]  # views: the intersection is written in place
        np.maximum(lo, lb, out=lo)
        np.minimum(hi, ub, out=hi)

    def block(self, x: np.ndarray, name: str) -> np.ndarray:
        """The part of a solution vector that is variable block `name`."""
        return x[self.layout.var[name]]


class QPBuilder:
    """Stacks the pieces into one QPProblem per step; the layout is fixed at construction."""

    def __init__(self, pieces: Sequence[Piece], n: int):
        self.pieces = list(pieces)
        self.layout = Layout.of(self.pieces, n)
        self._empty = QPProblem(self.layout)  # every step's problem starts as a copy of it
        for p in self.pieces:
            p.setup(self.layout)
            p.constant(self._empty)  # what no state changes, written once
        if not any(p.regularises for p in self.pieces):
            names = ", ".join(p.name for p in self.pieces)
            raise ConfigError(
                "controller.pieces",
                f"[{names}] leaves the QP's Hessian singular in the joint rates",
                "add 'regularisation'",
            )

    def __call__(self, terms: TaskTerms) -> QPProblem:
        qp = QPProblem(self.layout, self._empty)
        for p in self.pieces:
            p.layout = self.layout  # a piece shared by two problems (a constraint) reads this one's slices
            p.contribute(terms, qp)
        return qp
