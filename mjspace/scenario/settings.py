"""Scenarios as data: what a run simulates, with which controller and which settings.

A scenario is a TOML file with the tables below; every field has a default, so a file
names only what differs. The paper's experiments ship as ``mjspace/scenario/packaged/*.toml``.

    name = "circle"
    description = "..."

    [trajectory]
    kind = "circle"          # "hold" | "circle" | "sine" | "transport" | "waypoints"
    duration = 10.0          # [s] > 0
    attitude = [0, 0, 0]     # [rad] the target's fixed attitude as a rotation vector
    frame = "inertial"       # "inertial" | "base": frame the reference is given in
    pose = "full"            # "full": position and attitude tracked; "position": attitude free

    [controller]
    method = "qp"            # "qp" | "pi" (pseudoinverse) | "gp" (gradient projection)
    index = "ms"             # "mw" | "ms"
    alpha = 35.0             # QP weight of the manipulability gradient (>= 0)
    pieces = []              # the controller's pieces (mjspace.control.pieces); []: the method's
    ...

    [model]
    include_target = true    # target's mass in the controller's momentum model

    [plant]
    kind = "mujoco"          # "mujoco": MuJoCo closed loop (default) | "kinematic": the paper's
                             # kind of simulation, commanded rates integrated through Eq. 4
    integrator = "RK4"       # overrides the MJCF's option (MuJoCo names; mujoco plant only)
    timestep = 0.001         # [s] mujoco: physics step; kinematic: integration step

    [robot]
    name = "paper"           # "paper" | "three_arm" | "single_arm" (packaged robots)
    mjcf = "my_robot.xml"    # or a user MJCF following the convention (README); overrides name

    [target]                 # every key optional: absent = the robot's own target
    mass = 500.0             # [kg] > 0
    inertia = [10.0, 20.0, 20.0]   # [kg m^2] principal moments, or a full 3x3 [[...], [...], [...]]
    [target.grasp.left]      # a grasp frame tTe of arm "left" in the target frame
    pos = [-0.5, 0.4, 0.0]   # [m]
    quat = [0.7071, 0.0, -0.7071, 0.0]   # [w, x, y, z], unit

The loader and its validation live in :mod:`mjspace.scenario.toml_io`; the valid names
in :mod:`mjspace.scenario.names`.
"""

from __future__ import annotations

from dataclasses import dataclass, field

__all__ = [
    "Trajectory",
    "ControllerSettings",
    "ModelSettings",
    "PlantOverrides",
    "RobotSettings",
    "TargetSettings",
    "ObstacleSettings",
    "Scenario",
    "obstacle_list",
]


@dataclass
class Trajectory:
    kind: str = "hold"  # "hold" | "circle" | "sine" | "transport" | "waypoints"
    duration: float = 10.0  # [s]
    frame: str = "inertial"  # "inertial" | "base"
    pose: str = "full"  # "full" | "position"
    # hold: target stays at `position`
    position: tuple[float, float, float] = (2.5, 0.0, 0.0)  # [m]
    # circle: center + radius (cos w t, sin w t, 0), w = 2 pi / period
    center: tuple[float, float, float] = (1.7, 0.0, 0.0)  # [m]
    radius: float = 0.3  # [m]
    # sine: start + (speed t, amplitude sin(2 pi t / period), 0)
    start: tuple[float, float, float] = (1.5, 0.0, 0.0)  # [m]
    speed: float = 1.0 / 12.0  # [m/s]
    amplitude: float = 0.5  # [m]
    period: float = 10.0  # [s] circle: 10 (pi/5 rad/s); sine: 12 (pi/6 rad/s)
    # The target's desired (and initial) attitude: a rotation vector (axis * angle) in the
    # scenario's frame [rad], |attitude| <= pi; fixed over the run for hold/circle/sine, the start that
    # transport turns from; (0, 0, 0) for waypoints (they give their own). (0, 0, 0) is the paper's q_t = [1, 0, 0, 0].
    attitude: tuple[float, float, float] = (0.0, 0.0, 0.0)  # [rad]
    # transport: from `start`, move by `displacement` while turning by the rotation vector `rotation`
    # (both in the trajectory's frame) over `duration`, quintic time scaling (at rest at both ends)
    displacement: tuple[float, float, float] = (0.0, 0.0, 0.0)  # [m]
    rotation: tuple[float, float, float] = (0.0, 0.0, 0.0)  # [rad] rotation vector
    # waypoints: [{"t": [s], "pos": (3,) [m], "quat": (4,) [w, x, y, z]}, ...], the first at t = 0;
    # C2 spline in position and attitude, at rest at the first and the last (trajectories.py)
    waypoints: tuple = ()


@dataclass
class ControllerSettings:
    method: str = "qp"  # "qp" | "pi" | "gp"
    index: str = "mw"  # "mw" | "ms"
    alpha: float = 35.0  # QP gradient weight (Eq. 22a) [-], >= 0
    gp_gain: float = 1.0  # gradient-projection null-space gain k [-], >= 0
    normalize_gradient: bool = False  # scale grad m by 1/m (i.e. grad log m)
    feedback_gain: float = 40.0  # Lambda = gain * I [1/s], > 0
    rate_limit: float = 0.5  # |thetadot| <= rate_limit [rad/s], > 0
    control_period: float = 0.01  # [s], a multiple of the plant timestep
    gradient: str = "fast"  # "fast" (exact adjoint gradient) | "reference" (the paper's 42 central differences)
    gradient_step: float = 1e-6  # central-difference step [rad]
    # the online model: "compiled" (numba; agrees with "numpy" to round-off, tests) | "numpy"
    evaluator: str = "compiled"
    solver: str = "osqp"  # "osqp" (ADMM, default) | "daqp" (dense dual active set): the same problems
    eps: float = 1e-5  # OSQP eps_abs = eps_rel, then polished (control/solvers.py)
    relax_damping: float = 1e-4  # mu: rate damping of the relaxed QP (only where Eq. 22 is infeasible) [-]
    damping_threshold: float = 1e-3  # sigma_min(J) below which J J^T is damped
    feasibility_lp: bool = False  # per-step smallest max joint rate that meets the equality
    # the controller's pieces (mjspace.control.pieces), in order; empty: the method's own composition
    pieces: tuple[str, ...] = ()
    # piece base_attitude (mjspace.control.pieces.base_attitude); at the defaults it bounds nothing
    base_rate_limit: float = 10.0  # each inertial component of the base's angular velocity [rad/s]; 10: no bound
    base_rotation_limit: float = 3.141592653589793  # the angle the base has turned since the start [rad]; pi: no bound
    base_rotation_gain: float = 0.1  # velocity-damper gain in (0, 1] (measured choice: pieces/base_attitude.py)
    base_attitude_weight: float = 0.0  # cost 1/2 w |omega_b|^2 [s/rad], the unit of the rate regularisation W
    # piece joint_limits (mjspace.control.pieces.joint_limits)
    joint_limit_margin: float = 0.0  # [rad] each joint kept this far inside its range
    joint_limit_gain: float = 0.1  # velocity-damper gain in (0, 1] (measured choice: pieces/joint_limits.py)
    # piece collision_avoidance (mjspace.control.pieces.collision_avoidance)
    collision_margin: float = 0.05  # [m] smallest distance the damper keeps between a checked pair
    collision_detection_distance: float = 0.3  # [m] pairs closer than this get a row
    collision_gain: float = 0.1  # velocity-damper gain in (0, 1] (measured choice: pieces/collision_avoidance.py)


@dataclass
class ModelSettings:
    include_target: bool = True  # target's mass and inertia in the controller's momentum model
    grasp_branch: int = 0  # starting grasp: 0 = global minimum-norm grasp, k = each arm's k-th next local minimum


@dataclass
class PlantOverrides:
    kind: str = "mujoco"  # "mujoco" (MuJoCo closed loop) | "kinematic" (commanded rates integrated exactly)
    integrator: str | None = None  # None: the MJCF's (mujoco plant only)
    timestep: float | None = None  # [s]; None: the MJCF's (mujoco), the control period (kinematic)
    servo_time_constant: float | None = None  # [s] joint-rate servo time constant; None: the MJCF's (mujoco only)
    weld_tear_pos: float = 0.01  # weld violation [m] beyond which the run is invalid
    weld_tear_rot: float = 0.01  # [rad]
    # The reference has left the workspace (stop the run, do not follow it silently) when
    # the target is this far from it [m], or the index falls below this fraction of its start.
    abort_tracking_error: float = 0.5
    abort_index_ratio: float = 1e-3


@dataclass
class ObstacleSettings:
    """One obstacle, axis-aligned at the start (none by default): static (fixed in the inertial
    frame) or free-floating (its own free body in the plant, drifting and tumbling from the
    initial twist, never in contact with the robot: the plant has contacts off).

    A scenario gives one as the table ``[obstacle]``, or any number as the array of tables
    ``[[obstacle]]`` (then ``Scenario.obstacle`` is a tuple of them; ``obstacle_list``)."""

    name: str | None = None  # in the logs' pair names; None: "obstacle<i>", i its place in the list
    kind: str = "none"  # "none" | "sphere" | "capsule" | "box"
    position: tuple[float, float, float] = (0.0, 0.0, 0.0)  # [m] its centre
    # [m] sphere: (radius, 0, 0); capsule: (radius, half-length along z, 0); box: half extents. Given
    # as 1, 2 or 3 numbers (the kind's count), or 3 for any kind (the ones it does not use ignored)
    size: tuple[float, float, float] = (0.1, 0.1, 0.1)
    floating: bool = False  # True: a free body in the plant, its pose measured each step
    velocity: tuple[float, float, float] = (0.0, 0.0, 0.0)  # [m/s] floating: initial, inertial frame
    angular_velocity: tuple[float, float, float] = (0.0, 0.0, 0.0)  # [rad/s] floating: initial, inertial
    mass: float = 10.0  # [kg] floating: uniform density (its inertia from its shape, by MuJoCo)


@dataclass
class RobotSettings:
    name: str = "paper"  # "paper" | "three_arm" | "single_arm"
    mjcf: str | None = None  # path to a user MJCF (README "Bring your own robot"); overrides name
    # [rad] narrow every joint's range to [joint_lower, joint_upper] (within its own); None: the robot's
    joint_lower: float | None = None
    joint_upper: float | None = None


@dataclass
class TargetSettings:
    """The held target; None keeps the robot's own (the MJCF's and the robot data's)."""

    mass: float | None = None  # [kg]
    inertia: tuple | None = None  # [kg m^2] about the centre of mass: 3 principal moments or a 3x3 (rows)
    grasp: dict | None = None  # {arm: {"pos": (3,) [m], "quat": (4,) [w, x, y, z]}}: grasp frames tTe


@dataclass
class Scenario:
    name: str = "custom"
    description: str = ""
    trajectory: Trajectory = field(default_factory=Trajectory)
    controller: ControllerSettings = field(default_factory=ControllerSettings)
    model: ModelSettings = field(default_factory=ModelSettings)
    plant: PlantOverrides = field(default_factory=PlantOverrides)
    robot: RobotSettings = field(default_factory=RobotSettings)
    target: TargetSettings = field(default_factory=TargetSettings)
    # the table [obstacle] (kind "none": no obstacle), or the array of tables [[obstacle]]
    obstacle: ObstacleSettings | tuple[ObstacleSettings, ...] = field(default_factory=ObstacleSettings)


def obstacle_list(obstacle: ObstacleSettings | tuple[ObstacleSettings, ...]) -> tuple[ObstacleSettings, ...]:
    """A scenario's obstacles as a tuple: the [[obstacle]] list, or the one [obstacle] table (none
    when its kind is "none")."""
    if isinstance(obstacle, ObstacleSettings):
        return () if obstacle.kind == "none" else (obstacle,)
    return tuple(obstacle)
