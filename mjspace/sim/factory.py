"""One place that builds a run's parts from a scenario: robot, plant, task model, controller,
reference and the starting grasp, handed to :class:`~mjspace.sim.loop.Simulation`."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import mujoco
import numpy as np

from ..control import TaskModel, clearance, make_controller
from ..control.pieces.servo_lag import ClosedChainInertia, ServoLag
from ..errors import ConfigError
from ..model.evaluator import ChainEvaluator
from ..model.ik import grasp_configuration
from ..model.kinematics import ChainModel
from ..model.lie import make_transform, quat_to_mat
from ..model.momentum import MomentumModel
from ..robot.schema import RobotDescription
from ..scenario.settings import Scenario, TargetSettings
from ..scenario.trajectories import make_reference
from .kinematic_plant import KinematicPlant
from .loop import Simulation
from .mjcf_reader import load_robot
from .modelcheck import check_plant
from .plant import Plant, PlantInterface

__all__ = ["build_simulation", "build_plant", "scenario_robot", "servo_model", "with_target"]


def build_plant(
    scenario: Scenario, robot: RobotDescription, model_path: str | Path, set_target: bool = False
) -> PlantInterface:
    """The plant the scenario's [plant] table asks for: MuJoCo (default) or the kinematic plant,
    whose step defaults to the control period. set_target: the file's target gets `robot`'s
    (the scenario's [target]; mjspace.sim.plant.Plant). ModelError if the MJCF is not `robot`'s."""
    p = scenario.plant
    obstacles = clearance.obstacles_of(scenario.obstacle)
    if p.kind == "kinematic":
        for ob in obstacles:
            if ob.floating:  # the scenario loader says so too; this for scenarios built in code
                raise ConfigError(
                    f"{ob.field}.floating", "the kinematic plant has no free bodies", "plant.kind = 'mujoco'"
                )
        step = p.timestep or scenario.controller.control_period
        # the model pass in the implementation the run's controller uses (no numba on the numpy one)
        kin = KinematicPlant(
            robot, model_path, timestep=step, set_target=set_target, model=scenario.controller.evaluator
        )
        check_plant(kin.mujoco, robot)  # one robot per run: the MJCF its logs draw is the model's robot
        return kin
    plant = Plant(
        robot, model_path, p.integrator, p.timestep, p.servo_time_constant, set_target=set_target, obstacles=obstacles
    )
    check_plant(plant, robot)  # one robot per run: the plant's MJCF is the model's robot
    return plant


def build_simulation(
    scenario: Scenario, model_path: str | Path | None = None, robot: RobotDescription | None = None
) -> Simulation:
    """The Simulation `scenario` describes.

    The robot (one per run): `robot` if given, else the scenario's [robot] (a packaged robot, or
    the robot read from its `mjcf` file). The plant runs the MJCF at `model_path` (default: that
    robot's own file), which must describe the same robot. The scenario's [target], if it names
    one, replaces the robot's target in model and plant alike.
    Raises ConfigError for settings the parts reject, ModelError for a model file that does
    not match the robot (any quantity modelcheck.compare_plant lists) or breaks the MJCF
    convention, UnreachableError when the reference starts out of reach.
    """
    sc = scenario
    if robot is None:
        robot, own_file = scenario_robot(sc)
        model_path = own_file if model_path is None else model_path
    elif model_path is None:
        raise ValueError("build_simulation: a robot needs its model_path")
    held = with_target(robot, sc.target)
    robot, own_target = held, held is robot
    robot = with_joint_range(robot, sc.robot.joint_lower, sc.robot.joint_upper)
    chain = ChainModel(robot)
    plant = build_plant(sc, robot, model_path, set_target=not own_target)
    reference = make_reference(sc.trajectory)
    task = TaskModel(
        chain, sc.controller, include_target=sc.model.include_target, frame=sc.trajectory.frame, pose=sc.trajectory.pose
    )
    theta0, residual = grasp_configuration(
        chain, reference.position(0.0), reference.quat_at(0.0), branch=sc.model.grasp_branch
    )
    # The controller's own geometry (collision_avoidance, and every run's clearance figures): its
    # pairs are the ones that do not touch at the start grasp (base at the origin, as the loop starts)
    start = task.eval.state(np.zeros(3), np.eye(3), theta0)
    compiled = sc.controller.evaluator == "compiled"  # numba loaded anyway: the compiled broad phase too
    task.clearance, left_out = clearance.for_run(chain, plant.model_path, sc.obstacle, start, theta0, compiled)
    controller = make_controller(task)
    if any(p.reads_servo_model for p in controller.pieces):  # else the loop need not track the servos
        task.servo = servo_model(sc, plant, task)
    sim = Simulation(sc, robot, plant, task, controller, reference, theta0, residual)
    sim.pairs_left_out = left_out
    return sim


def servo_model(scenario: Scenario, plant: PlantInterface, task: TaskModel) -> ServoLag:
    """The controller's model of the plant's joint-rate servos (the limit pieces' dampers): each
    actuator's gain (as the plant scaled it to the scenario's servo time constant) and command
    filter (dyntype filter) and each joint's armature from the plant's MJCF, and the closed chain's
    inertia from the task's analytical model (with the target: its own evaluator if the task's
    model leaves it out); no servos for the kinematic plant, which integrates the commands exactly."""
    T = scenario.controller.control_period
    if plant.kind == "kinematic":
        return ServoLag(T, np.zeros(task.chain.n))
    assert isinstance(plant, Plant)
    m = plant.model
    filt = m.actuator_dyntype[plant.actuators] == mujoco.mjtDyn.mjDYN_FILTER
    own = not task.momentum.include_target  # the servo model needs the target in the inertia
    ev = (
        ChainEvaluator(task.chain, MomentumModel(task.chain, include_target=True), task.rate_limit)
        if own
        else task.eval
    )
    chain = ClosedChainInertia(task.chain, m.dof_armature[plant.joint_dof], ev, reevaluate=own)
    filters = np.where(filt, m.actuator_dynprm[plant.actuators, 0], 0.0)
    return ServoLag(T, filters, m.actuator_gainprm[plant.actuators, 0].copy(), chain)


def scenario_robot(scenario: Scenario) -> tuple[RobotDescription, Path]:
    """The scenario's [robot] and the MJCF file it comes with (mjcf_reader.load_robot), before [target]."""
    return load_robot(scenario.robot.name, scenario.robot.mjcf)


def with_joint_range(robot: RobotDescription, lower: float | None, upper: float | None) -> RobotDescription:
    """The robot with every joint's range narrowed to [lower, upper] [rad] (None: that end as it is);
    a range only the controller and the figures see (the plant has no hard stops)."""
    if lower is None and upper is None:
        return robot
    lo = -np.inf if lower is None else lower
    hi = np.inf if upper is None else upper
    if lo >= hi:
        raise ConfigError("robot.joint_lower", f"{lo} rad is not below robot.joint_upper = {hi} rad", "lower < upper")

    def narrow(j):
        return dataclasses.replace(j, range=(max(j.range[0], lo), min(j.range[1], hi)))

    arms = tuple(dataclasses.replace(a, joints=tuple(narrow(j) for j in a.joints)) for a in robot.arms)
    return dataclasses.replace(robot, arms=arms)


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
