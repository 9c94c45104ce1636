"""mjspace: cooperative manipulation by free-floating multi-arm space robots.

The public API, by layer (each package imports only those above it in this list):
``robot`` (the description) -> ``model`` (numpy only) -> ``scenario`` (settings, TOML) ->
``control`` (task terms, controllers) -> ``recorders`` (log sinks) -> ``sim`` (MuJoCo plant,
closed loop, run folders) -> ``paper``, ``bench``, ``cli`` (applications).

Names are imported on first use, so ``import mjspace`` (or ``mjspace.model``) does not load
MuJoCo, the solvers or the log writers.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

# name -> the module that defines it
_EXPORTS = {
    "MjspaceError": "errors",
    "ConfigError": "errors",
    "ModelError": "errors",
    "UnreachableError": "errors",
    "QuaternionError": "errors",
    "SimulationFault": "errors",
    "LogError": "errors",
    "RobotDescription": "robot",
    "ArmDescription": "robot",
    "paper_robot": "robot",
    "packaged_robot": "robot",
    "ChainModel": "model",
    "MomentumModel": "model",
    "ManipulabilityModel": "model",
    "ChainEvaluator": "model",
    "grasp_configuration": "model",
    "index_w": "model",
    "index_s": "model",
    "Scenario": "scenario",
    "Trajectory": "scenario",
    "ControllerSettings": "scenario",
    "ModelSettings": "scenario",
    "PlantOverrides": "scenario",
    "load_scenario": "scenario",
    "scenario_names": "scenario",
    "with_overrides": "scenario",
    "scenario_to_toml": "scenario",
    "TaskModel": "control",
    "TaskTerms": "control",
    "Command": "control",
    "make_controller": "control",
    "StepRecord": "recorders",
    "RunContext": "recorders",
    "Recorder": "recorders",
    "McapRecorder": "recorders",
    "RerunRecorder": "recorders",
    "Plant": "sim",
    "Simulation": "sim",
    "RunResult": "sim",
    "execute": "sim",
    "RunOutcome": "sim",
    "validate_trace": "sim.validation",
    "Budgets": "sim.validation",
    "validate_run": "sim.replay",
}

__all__ = [
    "ArmDescription",
    "Budgets",
    "ChainEvaluator",
    "ChainModel",
    "Command",
    "ConfigError",
    "ControllerSettings",
    "LogError",
    "ManipulabilityModel",
    "McapRecorder",
    "MjspaceError",
    "ModelError",
    "ModelSettings",
    "MomentumModel",
    "Plant",
    "PlantOverrides",
    "QuaternionError",
    "Recorder",
    "RerunRecorder",
    "RobotDescription",
    "RunContext",
    "RunOutcome",
    "RunResult",
    "Scenario",
    "Simulation",
    "SimulationFault",
    "StepRecord",
    "TaskModel",
    "TaskTerms",
    "Trajectory",
    "UnreachableError",
    "execute",
    "grasp_configuration",
    "index_s",
    "index_w",
    "load_scenario",
    "make_controller",
    "paper_robot",
    "packaged_robot",
    "scenario_names",
    "scenario_to_toml",
    "validate_run",
    "validate_trace",
    "with_overrides",
]


def __getattr__(name: str) -> Any:
    if name in _EXPORTS:
        value = getattr(importlib.import_module(f".{_EXPORTS[name]}", __name__), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


if TYPE_CHECKING:
    from .control import Command, TaskModel, TaskTerms, make_controller
    from .errors import (
        ConfigError,
        LogError,
        MjspaceError,
        ModelError,
        QuaternionError,
        SimulationFault,
        UnreachableError,
    )
    from .model import (
        ChainEvaluator,
        ChainModel,
        ManipulabilityModel,
        MomentumModel,
        grasp_configuration,
        index_s,
        index_w,
    )
    from .recorders import McapRecorder, Recorder, RerunRecorder, RunContext, StepRecord
    from .robot import ArmDescription, RobotDescription, packaged_robot, paper_robot
    from .scenario import (
        ControllerSettings,
        ModelSettings,
        PlantOverrides,
        Scenario,
        Trajectory,
        load_scenario,
        scenario_names,
        scenario_to_toml,
        with_overrides,
    )
    from .sim import Plant, RunOutcome, RunResult, Simulation, execute
    from .sim.replay import validate_run
    from .sim.validation import Budgets, validate_trace
