"""Joint-rate controllers composed of pieces: the paper's QP and the two classical baselines.

Each sees only the measured state (through :class:`TaskModel`) and returns a Command. A
controller is a list of pieces (:mod:`.pieces`) plus a solver: a QP backend (:mod:`.solvers`)
or the closed-form pseudoinverse; :mod:`.compositions` names today's three.
"""

from .closed_form import ClosedFormController
from .compositions import COMPOSITIONS, Controller, make_controller, make_pieces
from .farkas import farkas_margin
from .pieces import PIECES, Piece
from .problem import QPBuilder, QPProblem
from .qp import QPController
from .solvers import SOLVERS, DaqpSolver, OsqpSolver, Solution, make_solver
from .task import Command, TaskModel, TaskTerms

__all__ = [
    "Command",
    "TaskModel",
    "TaskTerms",
    "Piece",
    "PIECES",
    "QPProblem",
    "QPBuilder",
    "QPController",
    "ClosedFormController",
    "Controller",
    "COMPOSITIONS",
    "make_controller",
    "make_pieces",
    "SOLVERS",
    "DaqpSolver",
    "OsqpSolver",
    "make_solver",
    "Solution",
    "farkas_margin",
]
