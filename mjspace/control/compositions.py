"""Controllers as compositions: a method names its pieces and how they are solved.

    qp  closed_chain + manipulability + rate_limit + regularisation, a QP (controller.solver)
    pi  closed_chain, in closed form (the damped pseudoinverse)
    gp  closed_chain + null_space_gradient, in closed form

A scenario's ``controller.pieces`` replaces the method's list (empty: the method's own).
"""

from __future__ import annotations

from ..errors import ConfigError
from .closed_form import ClosedFormController
from .pieces import PIECES, Piece
from .qp import QPController
from .solvers import make_solver
from .task import TaskModel

__all__ = ["COMPOSITIONS", "make_controller", "make_pieces", "Controller"]

# method -> (default pieces, solved as a QP?)
COMPOSITIONS: dict[str, tuple[tuple[str, ...], bool]] = {
    "qp": (("closed_chain", "manipulability", "rate_limit", "regularisation"), True),
    "pi": (("closed_chain",), False),
    "gp": (("closed_chain", "null_space_gradient"), False),
}

Controller = QPController | ClosedFormController


def make_pieces(task: TaskModel, names: tuple[str, ...] | list[str]) -> list[Piece]:
    """The piece objects named `names`, in order, for `task`."""
    out = []
    for name in names:
        if name not in PIECES:
            raise ConfigError("controller.pieces", f"unknown piece {name!r}", ", ".join(sorted(PIECES)))
        out.append(PIECES[name](task))
    return out


def make_controller(task: TaskModel) -> Controller:
    """The controller task.settings names: its method's composition (or its own pieces list)."""
    s = task.settings
    if s.method not in COMPOSITIONS:
        raise ConfigError("controller.method", f"unknown controller {s.method!r}", ", ".join(COMPOSITIONS))
    default, as_qp = COMPOSITIONS[s.method]
    pieces = make_pieces(task, tuple(s.pieces) or default)
    if as_qp:
        eps = float(s.eps)
        return QPController(task, pieces, make_solver(s.solver, eps), make_solver(s.solver, eps), name=s.method)
    return ClosedFormController(task, pieces, name=s.method)
