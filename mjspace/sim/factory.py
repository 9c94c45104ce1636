"""One place that builds a run's parts from a scenario: robot, plant, task model, controller,
reference and the starting grasp, handed to :class:`~mjspace.sim.loop.Simulation`."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..control import TaskModel, clearance, make_controller
from ..model.ik import grasp_configuration
from ..model.kinematics import ChainModel
from ..robot.description import Robot, paper_robot
from ..scenario.settings import Scenario
from ..scenario.trajectories import make_reference
from .kinematic_plant import KinematicPlant
from .loop import Simulation
from .modelcheck import check_plant
from .plant import DEFAULT_MODEL, Plant, PlantInterface

__all__ = ["build_simulation", "build_plant"]


def build_plant(scenario: Scenario, robot: Robot, model_path: str | Path = DEFAULT_MODEL) -> PlantInterface:
    """The plant the scenario's [plant] table asks for: MuJoCo (default) or the kinematic plant,
    whose step defaults to the control period. ModelError if the MJCF is not `robot`'s."""
    p = scenario.plant
    if p.kind == "kinematic":
        kin = KinematicPlant(robot, model_path, timestep=p.timestep or scenario.controller.control_period)
        check_plant(kin.mujoco, robot)  # one robot per run: the MJCF its logs draw is the model's robot
        return kin
    plant = Plant(robot, model_path, p.integrator, p.timestep, p.servo_time_constant)
    check_plant(plant, robot)  # one robot per run: the plant's MJCF is the model's robot
    return plant


def build_simulation(
    scenario: Scenario, model_path: str | Path = DEFAULT_MODEL, robot: Robot | None = None
) -> Simulation:
    """The Simulation `scenario` describes, on the MJCF at `model_path` of `robot` (default: the paper's).

    Raises ConfigError for settings the parts reject, ModelError for a model file that does
    not match the robot (any quantity modelcheck.compare_plant lists), UnreachableError when the
    reference starts out of reach.
    """
    sc = scenario
    robot = paper_robot() if robot is None else robot
    chain = ChainModel(robot)
    plant = build_plant(sc, robot, model_path)
    reference = make_reference(sc.trajectory)
    task = TaskModel(
        chain, sc.controller, include_target=sc.model.include_target, frame=sc.trajectory.frame, pose=sc.trajectory.pose
    )
    theta0, residual = grasp_configuration(chain, reference.position(0.0), reference.quat, branch=sc.model.grasp_branch)
    # The controller's own geometry (collision_avoidance, and every run's clearance figures): its
    # pairs are the ones that do not touch at the start grasp (base at the origin, as the loop starts)
    start = task.eval.state(np.zeros(3), np.eye(3), theta0)
    task.clearance, left_out = clearance.for_run(chain, plant.model_path, sc.obstacle, start, theta0)
    controller = make_controller(task)
    sim = Simulation(sc, robot, plant, task, controller, reference, theta0, residual)
    sim.pairs_left_out = left_out
    return sim
