"""One place that builds a run's parts from a scenario: robot, plant, task model, controller,
reference and the starting grasp, handed to :class:`~mjspace.sim.loop.Simulation`."""

from __future__ import annotations

from pathlib import Path

from ..control import TaskModel, make_controller
from ..model.ik import grasp_configuration
from ..model.kinematics import ChainModel
from ..robot.description import Robot, paper_robot
from ..scenario.settings import Scenario
from ..scenario.trajectories import make_reference
from .loop import Simulation
from .plant import DEFAULT_MODEL, Plant

__all__ = ["build_simulation"]


def build_simulation(
    scenario: Scenario, model_path: str | Path = DEFAULT_MODEL, robot: Robot | None = None
) -> Simulation:
    """The Simulation `scenario` describes, on the MJCF at `model_path` of `robot` (default: the paper's).

    Raises ConfigError for settings the parts reject, ModelError for a model file that does
    not match the robot, UnreachableError when the reference starts out of reach.
    """
    sc = scenario
    robot = paper_robot() if robot is None else robot
    chain = ChainModel(robot)
    plant = Plant(robot, model_path, sc.plant.integrator, sc.plant.timestep)
    reference = make_reference(sc.trajectory)
    task = TaskModel(
        chain, sc.controller, include_target=sc.model.include_target, frame=sc.trajectory.frame, pose=sc.trajectory.pose
    )
    controller = make_controller(task)
    theta0, residual = grasp_configuration(chain, reference.position(0.0), reference.quat, branch=sc.model.grasp_branch)
    return Simulation(sc, robot, plant, task, controller, reference, theta0, residual)
