"""The step record: one control step's data, fed unchanged to every recorder.

All vectors are numpy arrays in SI units, inertial frame unless the name says otherwise;
quaternions are [w, x, y, z]; twists are [linear; angular]. Momentum is [P; L] with L
about the system's centre of mass (see mjspace.sim.validation).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["StepRecord", "RunContext", "Recorder"]


@dataclass
class StepRecord:
    step: int  # control step index, 0-based
    time: float  # simulation time [s]
    # plant state, MuJoCo order
    qpos: np.ndarray  # (nq,)
    qvel: np.ndarray  # (nv,) MuJoCo convention: free-joint angular velocity in the BODY frame
    body_pos: np.ndarray  # (nbody, 3) MuJoCo xpos, world body first
    body_quat: np.ndarray  # (nbody, 4) MuJoCo xquat [w, x, y, z]
    # the measured state, as the controller sees it
    base_pos: np.ndarray  # (3,) [m]
    base_quat: np.ndarray  # (4,)
    base_twist: np.ndarray  # (6,) [m/s, rad/s], inertial frame
    theta: np.ndarray  # (n,) [rad]
    thetadot: np.ndarray  # (n,) [rad/s]
    target_pos: np.ndarray  # (3,)
    target_quat: np.ndarray  # (4,)
    target_twist: np.ndarray  # (6,)
    # reference
    target_pos_des: np.ndarray  # (3,)
    target_quat_des: np.ndarray  # (4,)
    target_twist_des: np.ndarray  # (6,)
    # command
    command: np.ndarray  # (n,) joint-rate command [rad/s]
    controller: str
    solver_status: str  # "solved", "relaxed", "pinv", ...
    solver_iterations: int
    equality_miss: float  # |J thetadot - rhs| of the closed-chain equality [m/s, rad/s mixed norm]
    relaxed: bool  # the rate limits could not meet the equality; a relaxed problem was solved
    damping: float  # damping added to J J^T (0 when not near-singular)
    control_time: float  # wall time of the control step [s]
    # metrics
    mw: float
    ms: float
    manip_matrix: np.ndarray  # (6, 6) M = A^T A, the target-velocity ellipsoid x^T M x <= 1
    track_err_pos: float  # |r_t - r_t^d| [m]
    track_err_rot: float  # |log(R_t^d R_t^T)| [rad]
    weld_err_pos: float  # max over welds of the position violation [m]
    weld_err_rot: float  # max over welds of the rotation violation [rad]
    # momentum validation
    momentum_plant: np.ndarray  # (6,) [kg m/s, N m s] from MuJoCo
    momentum_model: np.ndarray  # (6,) analytical model at the plant's state
    base_twist_pred: np.ndarray  # (6,) -H_bc^-1 H_mc thetadot
    extra: dict[str, Any] = field(default_factory=dict)
    # the base's attitude: angle of R_b R_b(0)^T, its rotation since the run started [rad]
    base_rotation: float = float("nan")
    # the smallest distance of any checked geometry pair [m] (negative: penetration depth; at most
    # the clearance range, 0.5 m), and which pair
    clearance_min: float = float("nan")
    clearance_pair: str = ""
    # the smallest distance of any joint to the nearer end of its range [rad] (negative: outside)
    joint_range_margin: float = float("nan")


@dataclass
class RunContext:
    """What a recorder needs to open its files."""

    out_dir: Path
    model: Any  # mujoco.MjModel of the plant
    mjcf_xml: str  # the robot MJCF text (attachment)
    scenario_toml: str  # the scenario as TOML (attachment)
    metadata: dict[str, str]  # package versions, model hash, parameters (flat, str values)
    joint_names: list[str]
    rate_limit: np.ndarray  # (n,) [rad/s]
    reference_path: np.ndarray | None = None  # (K, 3) desired target positions to draw


class Recorder:
    """A sink for step records. Subclasses write files; close() must run in a finally."""

    def open(self, ctx: RunContext) -> None:  # pragma: no cover - interface
        raise NotImplementedError

    def record(self, rec: StepRecord) -> None:  # pragma: no cover - interface
        raise NotImplementedError

    def close(self, summary: dict | None) -> None:  # pragma: no cover - interface
        raise NotImplementedError
