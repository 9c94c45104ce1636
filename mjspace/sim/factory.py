"""One place that builds a run's parts from a scenario: robot, plant, task model, controller,
reference and the starting grasp, handed to :class:`~mjspace.sim.loop.Simulation`."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..control import TaskModel, make_controller
from ..errors import ConfigError
from ..model.ik import grasp_configuration
from ..model.kinematics import ChainModel
from ..model.lie import make_transform, quat_to_mat
from ..robot.schema import RobotDescription
from ..scenario.settings import Scenario, TargetSettings
from ..scenario.trajectories import make_reference
from .loop import Simulation
from .mjcf_reader import load_robot
from .plant import Plant

__all__ = ["build_simulation", "with_target"]


def build_simulation(
    scenario: Scenario, model_path: str | Path | None = None, robot: RobotDescription | None = None
) -> Simulation:
    """The Simulation `scenario` describes.

    The robot: `robot` on the MJCF at `model_path` if both are given; else the robot of
    `model_path` (a packaged robot's generated file, or a copy, with its data; any other file
    read by mjcf_reader); else the scenario's [robot]. The scenario's [target], if it names one,
    replaces the robot's target in model and plant alike.
    Raises ConfigError for settings the parts reject, ModelError for a model file that does
    not match the robot or the convention, UnreachableError when the reference starts out of reach.
    """
    sc = scenario
    if robot is None:
        robot, model_path = (
            load_robot(sc.robot.name, sc.robot.mjcf) if model_path is None else load_robot(mjcf=model_path)
        )
    elif model_path is None:
        raise ValueError("build_simulation: a robot needs its model_path")
    held = with_target(robot, sc.target)
    robot, own_target = held, held is robot
    chain = ChainModel(robot)
    plant = Plant(robot, model_path, sc.plant.integrator, sc.plant.timestep, set_target=not own_target)
    reference = make_reference(sc.trajectory)
    task = TaskModel(
        chain, sc.controller, include_target=sc.model.include_target, frame=sc.trajectory.frame, pose=sc.trajectory.pose
    )
    controller = make_controller(task)
    theta0, residual = grasp_configuration(
        chain, reference.position(0.0), reference.quat_at(0.0), branch=sc.model.grasp_branch
    )
    return Simulation(sc, robot, plant, task, controller, reference, theta0, residual)


def with_target(robot: RobotDescription, target: TargetSettings) -> RobotDescription:
    """The robot holding the scenario's target (the robot itself when the scenario changes nothing)."""
    if target.mass is None and target.inertia is None and not target.grasp:
        return robot
    grasps = None
    if target.grasp:
        names = [a.name for a in robot.arms]
        unknown = sorted(set(target.grasp) - set(names))
        if unknown:
            raise ConfigError(
                "target.grasp",
                f"no arm named {', '.join(map(repr, unknown))} on robot {robot.name!r}",
                "the robot's arms: " + ", ".join(names),
            )
        grasps = {
            k: make_transform(quat_to_mat(np.asarray(g["quat"], float)), np.asarray(g["pos"], float))
            for k, g in target.grasp.items()
        }
    inertia = None if target.inertia is None else np.asarray(target.inertia, float)
    return robot.with_target(mass=target.mass, inertia=inertia, grasps=grasps)
