"""MuJoCo as the plant and the closed loop around it: the model file, the plant, the loop, run
folders, the summary and the momentum validation."""

from .loop import RunResult, Simulation, Trace
from .plant import DEFAULT_MODEL, Plant, PlantState
from .runner import RunOutcome, execute

__all__ = ["Plant", "PlantState", "DEFAULT_MODEL", "Simulation", "Trace", "RunResult", "execute", "RunOutcome"]
