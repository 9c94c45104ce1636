"""What a piece of the controller is: an object that adds its part to the problem at each step.

A piece has a registry name, declares the variables it adds beyond the joint rates and
the rows it adds (fixed for the run: a limit inactive at some state still fills its rows,
with infinite bounds), and at each step writes into the QP (:class:`~mjspace.control.
problem.QPProblem`): cost terms (`add_cost`), equality rows (`A_eq`, `b_eq` in its row
slice), inequality rows (`A_in`, `l_in`, `u_in`) and bounds (`bound`). The closed-form
solver (pseudoinverse) asks each piece for its `null_space_term` or its `rate_bounds`.

Where the task's rows cannot be met within the other constraints (Eq. 22 infeasible), the QP
controller solves a relaxed problem made of each piece's :meth:`Piece.relaxed` variant: the
task piece's rows gain a miss variable with cost 1/2 |s|^2, objectives are dropped or damped,
constraints (bounds, inequality rows) stay as they are (the default).

To add a piece: a module in this package with one subclass of :class:`Piece` decorated
with :func:`register`; its name is then valid in a scenario's ``controller.pieces``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, ClassVar

import numpy as np

if TYPE_CHECKING:
    from ..problem import QPProblem
    from ..task import TaskModel, TaskTerms

__all__ = ["Piece", "Layout", "THETADOT", "register", "PIECES"]

THETADOT = "thetadot"  # the joint-rate block, first in every problem

PIECES: dict[str, type[Piece]] = {}  # registry name -> piece class


def register(cls: type[Piece]) -> type[Piece]:
    """Class decorator: make `cls` available under `cls.name` in scenarios."""
    if cls.name in PIECES and PIECES[cls.name] is not cls:
        raise ValueError(f"two pieces named {cls.name!r}")
    PIECES[cls.name] = cls
    return cls


class Piece:
    """Base class: a piece that adds nothing. Subclasses override what they add."""

    name: ClassVar[str] = ""
    needs_gradient: ClassVar[bool] = False  # the task terms must carry the index's rate gradient
    regularises: ClassVar[bool] = False  # adds a positive definite cost on every joint rate
    reads_servo_model: ClassVar[bool] = False  # its bounds read task.servo (pieces.servo_lag)

    def __init__(self, task: TaskModel):
        self.task = task

    def variables(self) -> dict[str, int]:
        """Variable blocks this piece adds (name -> size), in order."""
        return {}

    def rows(self) -> tuple[int, int]:
        """(equality rows, inequality rows) this piece adds."""
        return 0, 0

    def setup(self, layout: Layout) -> None:
        """Called once by each problem builder the piece is part of (Eq. 22's and, through
        :meth:`relaxed`, the relaxed problem's), with that problem's layout; the slices are
        fixed from here on. Their layouts differ (the relaxed one adds the task's miss
        variables), so contribute() reads its slices from ``qp.layout``; ``self.layout`` is
        the layout of the problem being built (the builder sets it before each contribute)."""
        self.layout = layout

    def constant(self, qp: QPProblem) -> None:
        """Write the part of this piece's cost, rows and bounds that no state changes into `qp`, the empty
        problem every step's problem is copied from (called once per builder, after setup); contribute()
        then writes the rest. Default: nothing (contribute() writes it all)."""

    def contribute(self, terms: TaskTerms, qp: QPProblem) -> None:
        """Write this piece's cost, rows and bounds for the state `terms` describes."""

    def relaxed(self) -> Piece | None:
        """This piece in the relaxed problem (None: left out). Default: itself, unchanged, which is
        right for a constraint; an objective should return None or a copy damped to the order of
        relax_damping, so that the task's miss comes first."""
        return self

    def rate_bounds(self, terms: TaskTerms) -> tuple[np.ndarray, np.ndarray] | None:
        """For the closed-form solver: (lower, upper) (n,) [rad/s] joint-rate bounds it meets by
        joint clamping; None if the piece has none."""
        return None

    def null_space_term(self, terms: TaskTerms, null: np.ndarray) -> np.ndarray | None:
        """For the closed-form solver: the joint rate this piece adds through the task's null-space
        projector `null` (n, n); None if the piece has no closed form."""
        return None


@dataclass(frozen=True)
class Layout:
    """Where each variable block and each piece's rows sit in the stacked problem."""

    n: int  # joint rates
    var: dict[str, slice]  # block name -> columns
    eq: dict[str, slice]  # piece name -> equality rows
    ineq: dict[str, slice]  # piece name -> inequality rows
    nv: int
    n_eq: int
    n_in: int

    @classmethod
    def of(cls, pieces: Sequence[Piece], n: int) -> Layout:
        var, eq, ineq = {THETADOT: slice(0, n)}, {}, {}
        nv, me, mi = n, 0, 0
        for p in pieces:
            for name, size in p.variables().items():
                if name in var:
                    raise ValueError(f"variable block {name!r} declared twice")
                var[name] = slice(nv, nv + size)
                nv += size
            e, i = p.rows()
            eq[p.name], ineq[p.name] = slice(me, me + e), slice(mi, mi + i)
            me, mi = me + e, mi + i
        return cls(n=n, var=var, eq=eq, ineq=ineq, nv=nv, n_eq=me, n_in=mi)
