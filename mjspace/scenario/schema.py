"""The scenario schema: each TOML field's type, range and unit, table by table.

The order of the fields here is the order scenario_to_toml writes them; the TOML checker
(toml_io.py) validates against it, and a test keeps it in step with the dataclasses of
settings.py."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

from ..robot.description import ROBOT_NAMES
from . import names
from .settings import (
    ControllerSettings,
    ModelSettings,
    ObstacleSettings,
    PlantOverrides,
    RobotSettings,
    TargetSettings,
    Trajectory,
)
from .trajectories import KINDS

__all__ = [
    "Spec",
    "TOP",
    "TABLES",
    "TOP_KEYS",
    "DOTTED_KEYS",
    "INTEGRATORS",
    "num",
    "schema_fields",
    "dataclass_fields",
]

INTEGRATORS = names.INTEGRATORS


def num(x: float | None) -> str:
    """A bound as written in messages: integers without a decimal point."""
    if x is None:
        return "none"
    return repr(int(x)) if float(x).is_integer() and abs(x) < 1e15 else repr(x)


@dataclass(frozen=True)
class Spec:
    """How one field is typed and bounded.

    ``kind``: float | bool | str | enum | vec3 | size | names | inertia | grasps | waypoints.
    """

    kind: str
    lo: float | None = None
    lo_open: bool = False
    hi: float | None = None
    hi_open: bool = False
    choices: tuple[str, ...] = ()
    optional: bool = False  # None (absent) allowed
    nonempty: bool = False  # str: must not be blank
    unit: str = ""

    def valid(self, name: str) -> str:
        """Human-readable statement of what is valid, e.g. '0 < duration <= 3600 [s]'."""
        unit = f" [{self.unit}]" if self.unit else ""
        if self.kind == "float":
            if self.lo is None and self.hi is None:
                text = f"any finite number{unit}"
            else:
                if self.hi is None:  # only a lower bound: "alpha >= 0"
                    text = f"{name} {'>' if self.lo_open else '>='} {num(self.lo)}{unit}, finite"
                else:
                    text = name + f" {'<' if self.hi_open else '<='} {num(self.hi)}{unit}"
                    if self.lo is not None:
                        text = f"{num(self.lo)} {'<' if self.lo_open else '<='} " + text
        elif self.kind == "int":
            text = f"a whole number {num(self.lo)} <= {name} <= {num(self.hi)}"
        elif self.kind == "bool":
            text = "true or false"
        elif self.kind == "str":
            text = "a non-empty string" if self.nonempty else "a string"
        elif self.kind == "enum":
            text = "one of " + ", ".join(repr(c) for c in self.choices)
        elif self.kind == "vec3":
            text = f"3 numbers [x, y, z], each {num(self.lo)} <= x <= {num(self.hi)}{unit}"
        elif self.kind == "size":
            text = (
                f"the shape's sizes, each {num(self.lo)} < x <= {num(self.hi)}{unit}: [radius] for a sphere, "
                "[radius, half-length along z] for a capsule, [x, y, z] half extents for a box (or 3 numbers "
                "for any kind, those it does not use ignored)"
            )
        elif self.kind == "names":
            text = "a list of distinct names (lower case, digits, _), or [] for the default"
        elif self.kind == "inertia":
            text = (
                f"3 principal moments [Ixx, Iyy, Izz] or a symmetric 3x3 [[...], [...], [...]]{unit}, positive "
                "definite and physical (each principal moment <= the sum of the other two)"
            )
        elif self.kind == "waypoints":
            text = (
                "an array of tables [[trajectory.waypoints]] with t [s], pos = [x, y, z] [m] and quat = "
                "[w, x, y, z] (unit): at least 2, the first at t = 0, times increasing, every attitude "
                "within 180 deg of the first"
            )
        elif self.kind == "grasps":
            text = (
                "a table of arm names, each {pos = [x, y, z] [m], quat = [w, x, y, z] unit}: the grasp frame "
                "of that arm's end effector in the target frame"
            )
        else:  # pragma: no cover - schema bug
            raise AssertionError(self.kind)
        if self.optional:
            text += "; or leave the key out"
            if self.kind == "enum" or self.kind == "float":
                text += " for the MJCF's value"
        return text


def real(
    lo: float | None = None,
    hi: float | None = None,
    *,
    lo_open: bool = False,
    hi_open: bool = False,
    unit: str = "",
    optional: bool = False,
) -> Spec:
    return Spec("float", lo=lo, lo_open=lo_open, hi=hi, hi_open=hi_open, unit=unit, optional=optional)


def enum(*choices: str, optional: bool = False) -> Spec:
    return Spec("enum", choices=choices, optional=optional)


BOOL = Spec("bool")
# Physical ranges. Every number has both bounds: a value outside is a typo, not an experiment.
REACH = 5.0  # [m] beyond the arms' reach (4.1 m from the base at full stretch)
MAX_SPEED = 5.0  # [m/s] a target this fast leaves the 4 m workspace within a second
VEC_M = Spec("vec3", lo=-2 * REACH, hi=2 * REACH, unit="m")  # per coordinate
VEC_RAD = Spec("vec3", lo=-2 * math.pi, hi=2 * math.pi, unit="rad")  # a rotation vector, per coordinate

# Top-level scalars, then one table per dataclass. Order = order written to TOML.
TOP: dict[str, Spec] = {
    "name": Spec("str", nonempty=True),
    "description": Spec("str"),
}

TABLES: dict[str, tuple[type, dict[str, Spec]]] = {
    "trajectory": (
        Trajectory,
        {
            "kind": enum(*KINDS),
            "duration": real(0, 3600, lo_open=True, unit="s"),
            "frame": enum(*names.FRAMES),
            "pose": enum(*names.POSES),
            "position": VEC_M,
            "center": VEC_M,
            "radius": real(0, REACH, unit="m"),
            "start": VEC_M,
            "speed": real(-MAX_SPEED, MAX_SPEED, unit="m/s"),
            "amplitude": real(0, REACH, unit="m"),
            "period": real(0.1, 3600, unit="s"),
            "attitude": Spec("vec3", lo=-math.pi, hi=math.pi, unit="rad"),  # per element; |w| <= pi too
            "displacement": VEC_M,
            "rotation": VEC_RAD,
            "waypoints": Spec("waypoints"),
        },
    ),
    "controller": (
        ControllerSettings,
        {
            "method": enum(*names.METHODS),
            "index": enum(*names.INDICES),
            "alpha": real(0, 1e4),
            "gp_gain": real(0, 1e4),
            "normalize_gradient": BOOL,
            "feedback_gain": real(0, 1000, lo_open=True, unit="1/s"),
            "rate_limit": real(0, 100, lo_open=True, unit="rad/s"),
            "control_period": real(0, 1, lo_open=True, unit="s"),
            "gradient": enum(*names.GRADIENTS),
            "evaluator": enum(*names.EVALUATORS),
            "gradient_step": real(0, 1e-2, lo_open=True, unit="rad"),
            "solver": enum(*names.SOLVERS),
            "eps": real(0, 1e-2, lo_open=True),
            "relax_damping": real(0, 1, lo_open=True),
            "damping_threshold": real(0, 1),
            "feasibility_lp": BOOL,
            "pieces": Spec("names"),  # which names exist is the controller registry's to check
            "base_rate_limit": real(0, 10, lo_open=True, unit="rad/s"),
            "base_rotation_limit": real(0, math.pi, lo_open=True, unit="rad"),
            "base_rotation_gain": real(0, 1, lo_open=True),
            "base_attitude_weight": real(0, 1e6, unit="s/rad"),
            "joint_limit_margin": real(0, math.pi, unit="rad"),
            "joint_limit_gain": real(0, 1, lo_open=True),
            "collision_margin": real(0, 1, unit="m"),
            "collision_detection_distance": real(0, REACH, lo_open=True, unit="m"),
            "collision_gain": real(0, 1, lo_open=True),
        },
    ),
    "model": (
        ModelSettings,
        {
            "include_target": BOOL,
            "grasp_branch": Spec("int", lo=0, hi=20),
        },
    ),
    "robot": (
        RobotSettings,
        {
            "name": enum(*ROBOT_NAMES),
            "mjcf": Spec("str", nonempty=True, optional=True),
            "joint_lower": real(-2 * math.pi, 2 * math.pi, unit="rad", optional=True),
            "joint_upper": real(-2 * math.pi, 2 * math.pi, unit="rad", optional=True),
        },
    ),
    "target": (
        TargetSettings,
        {
            "mass": real(0, 1e6, lo_open=True, unit="kg", optional=True),
            "inertia": Spec("inertia", unit="kg m^2", optional=True),
            "grasp": Spec("grasps", optional=True),
        },
    ),
    "plant": (
        PlantOverrides,
        {
            "kind": enum(*names.PLANT_KINDS),
            "integrator": enum(*INTEGRATORS, optional=True),
            "timestep": real(0, 0.1, lo_open=True, unit="s", optional=True),
            "servo_time_constant": real(0, 1, lo_open=True, unit="s", optional=True),
            "weld_tear_pos": real(0, 1, lo_open=True, unit="m"),
            "weld_tear_rot": real(0, math.pi, lo_open=True, unit="rad"),
            "abort_tracking_error": real(0, 2 * REACH, lo_open=True, unit="m"),
            "abort_index_ratio": real(0, 1),
        },
    ),
    "obstacle": (
        ObstacleSettings,
        {
            "name": Spec("str", optional=True),  # lower case, digits, _ (checks.obstacle)
            "kind": enum(*names.OBSTACLES),
            "position": VEC_M,
            "size": Spec("size", lo=0, hi=REACH, unit="m"),
            "floating": BOOL,
            "velocity": Spec("vec3", lo=-1.0, hi=1.0, unit="m/s"),
            "angular_velocity": Spec("vec3", lo=-1.0, hi=1.0, unit="rad/s"),
            "mass": real(0, 1e4, lo_open=True, unit="kg"),
        },
    ),
}

TOP_KEYS: tuple[str, ...] = (*TOP, *TABLES)
DOTTED_KEYS: tuple[str, ...] = (*TOP, *(f"{t}.{k}" for t, (_, specs) in TABLES.items() for k in specs))


def schema_fields() -> dict[str, set[str]]:
    """Field names per table as the schema knows them (for the schema/dataclass sync test)."""
    return {t: set(specs) for t, (_, specs) in TABLES.items()}


def dataclass_fields() -> dict[str, set[str]]:
    return {t: {f.name for f in dataclasses.fields(cls)} for t, (cls, _) in TABLES.items()}
