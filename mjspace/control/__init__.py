"""Joint-rate controllers: pseudoinverse, gradient projection and the paper's QP.

Each sees only the measured state (through :class:`TaskModel`) and returns a Command.
"""

from ..errors import ConfigError
from .gradient_projection import GradientProjectionController
from .pseudoinverse import PseudoinverseController
from .qp import QPController, build_qp
from .task import Command, TaskModel, TaskTerms

__all__ = [
    "Command",
    "TaskModel",
    "TaskTerms",
    "QPController",
    "PseudoinverseController",
    "GradientProjectionController",
    "build_qp",
    "make_controller",
    "CONTROLLERS",
]

CONTROLLERS = {"qp": QPController, "pi": PseudoinverseController, "gp": GradientProjectionController}


def make_controller(task: TaskModel):
    """The controller named by task.settings.method."""
    method = task.settings.method
    if method not in CONTROLLERS:
        raise ConfigError("controller.method", f"unknown controller {method!r}", ", ".join(CONTROLLERS))
    return CONTROLLERS[method](task)
