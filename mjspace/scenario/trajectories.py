"""Target references with analytic twists (the paper's Sec. 4), vectorised over time.

Each reference gives, at time t [s], the desired target position [m], attitude (rotation
matrix, target -> scenario frame) and twist [v; w] [m/s, rad/s] in the frame the scenario
names (inertial by default; see mjspace.control.task for the base-frame reading). Kinds:

- ``hold``, ``circle``, ``sine``: the paper's; the attitude stays fixed at ``attitude`` (a
  rotation vector [rad]; the paper's q_t = [1, 0, 0, 0] by default).
- ``transport``: from ``start`` [m] with the attitude as grasped (``attitude``, the identity by
  default), move by ``displacement`` [m] while turning by the rotation vector ``rotation`` [rad] (both in the
  scenario's frame) over ``duration``, with quintic time scaling s(tau) = 10 tau^3 - 15 tau^4
  + 6 tau^5: at rest (zero velocity and acceleration) at both ends.
  p(t) = start + s displacement, R(t) = exp(s [rotation]x) exp([attitude]x), w = sdot rotation.
- ``waypoints``: target poses at given times, the first at t = 0. Position by a clamped
  cubic spline (C2, zero velocity at the first and last waypoint); attitude by a clamped
  cubic spline of the rotation vector relative to the first attitude, R(t) = R_0 exp([r(t)]x)
  (C2 on SO(3); every waypoint within 180 deg of the first), w = R_0 J_l(r) rdot with J_l the
  left Jacobian of SO(3). The pose holds after the last waypoint.

A trajectory kind is one entry of KINDS: a function filling the positions and one filling
their exact derivative, both reading their parameters from the Trajectory record (and, for a
kind that turns the target, the attitude and its rate). To add a kind: its functions and its
entry here, its parameters in scenario/settings.py's
Trajectory and their ranges in scenario/toml_io.py.
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from ..model.lie import mat_to_quat, quat_to_mat, skew, so3_exp, so3_log
from .settings import Trajectory

__all__ = ["Reference", "make_reference", "KINDS", "Kind"]

Fill = Callable[[Trajectory, np.ndarray, np.ndarray], None]  # (trajectory, t (...), out (..., 3))


def _hold_position(tr: Trajectory, t: np.ndarray, out: np.ndarray) -> None:
    out[...] = tr.position


def _at_rest(tr: Trajectory, t: np.ndarray, out: np.ndarray) -> None:
    pass  # out is zero


def _circle_position(tr: Trajectory, t: np.ndarray, out: np.ndarray) -> None:
    w = 2 * np.pi / tr.period
    out[..., 0] = tr.center[0] + tr.radius * np.cos(w * t)
    out[..., 1] = tr.center[1] + tr.radius * np.sin(w * t)
    out[..., 2] = tr.center[2]


def _circle_velocity(tr: Trajectory, t: np.ndarray, out: np.ndarray) -> None:
    w = 2 * np.pi / tr.period
    out[..., 0] = -tr.radius * w * np.sin(w * t)
    out[..., 1] = tr.radius * w * np.cos(w * t)


def _sine_position(tr: Trajectory, t: np.ndarray, out: np.ndarray) -> None:
    w = 2 * np.pi / tr.period
    out[..., 0] = tr.start[0] + tr.speed * t
    out[..., 1] = tr.start[1] + tr.amplitude * np.sin(w * t)
    out[..., 2] = tr.start[2]


def _sine_velocity(tr: Trajectory, t: np.ndarray, out: np.ndarray) -> None:
    w = 2 * np.pi / tr.period
    out[..., 0] = tr.speed
    out[..., 1] = tr.amplitude * w * np.cos(w * t)


def _quintic(tau: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """s(tau) and ds/dtau of the quintic rest-to-rest time scaling, tau clipped to [0, 1]."""
    tau = np.clip(tau, 0.0, 1.0)
    return tau**3 * (10 - 15 * tau + 6 * tau**2), 30 * tau**2 * (1 - tau) ** 2


def _transport_position(tr: Trajectory, t: np.ndarray, out: np.ndarray) -> None:
    s, _ = _quintic(t / tr.duration)
    out[...] = np.asarray(tr.start) + s[..., None] * np.asarray(tr.displacement)


def _transport_velocity(tr: Trajectory, t: np.ndarray, out: np.ndarray) -> None:
    _, ds = _quintic(t / tr.duration)
    out[...] = (ds / tr.duration)[..., None] * np.asarray(tr.displacement)


def _transport_rotation(tr: Trajectory, t: np.ndarray) -> np.ndarray:
    s, _ = _quintic(t / tr.duration)
    return so3_exp(s[..., None] * np.asarray(tr.rotation))


def _transport_angular_velocity(tr: Trajectory, t: np.ndarray, out: np.ndarray) -> None:
    _, ds = _quintic(t / tr.duration)
    out[...] = (ds / tr.duration)[..., None] * np.asarray(tr.rotation)


@functools.lru_cache(maxsize=16)
def _splines(waypoints: tuple) -> tuple:
    """(position spline, R_0, rotation-vector spline, last time) of ((t, pos, quat), ...) waypoints."""
    from scipy.interpolate import CubicSpline  # only for waypoints: scipy.interpolate is ~20 MB resident

    times = np.array([w[0] for w in waypoints], dtype=float)
    P = np.array([w[1] for w in waypoints], dtype=float)
    Rs = quat_to_mat(np.array([w[2] for w in waypoints], dtype=float))
    r = so3_log(Rs[0].T[None] @ Rs)  # rotation vectors relative to the first attitude (|r| < pi)
    pos = CubicSpline(times, P, axis=0, bc_type="clamped")
    return pos, Rs[0], CubicSpline(times, r, axis=0, bc_type="clamped"), float(times[-1])


def _waypoint_splines(tr: Trajectory) -> tuple:
    return _splines(tuple((w["t"], tuple(w["pos"]), tuple(w["quat"])) for w in tr.waypoints))


def _left_jacobian(r: np.ndarray) -> np.ndarray:
    """J_l(r) (..., 3, 3) of SO(3): d/dt exp([r]x) = [J_l(r) rdot]x exp([r]x)."""
    th = np.linalg.norm(r, axis=-1)[..., None, None]
    K = skew(r)
    small = th < 1e-6
    ts = np.where(small, 1.0, th)
    a = np.where(small, 0.5 - th**2 / 24.0, (1.0 - np.cos(ts)) / ts**2)
    b = np.where(small, 1.0 / 6.0 - th**2 / 120.0, (ts - np.sin(ts)) / ts**3)
    return np.eye(3) + a * K + b * (K @ K)


def _waypoints_position(tr: Trajectory, t: np.ndarray, out: np.ndarray) -> None:
    pos, _, _, t_end = _waypoint_splines(tr)
    out[...] = pos(np.clip(t, 0.0, t_end))


def _waypoints_velocity(tr: Trajectory, t: np.ndarray, out: np.ndarray) -> None:
    pos, _, _, t_end = _waypoint_splines(tr)
    inside = (t >= 0.0) & (t <= t_end)
    out[...] = np.where(inside[..., None], pos(np.clip(t, 0.0, t_end), 1), 0.0)


def _waypoints_rotation(tr: Trajectory, t: np.ndarray) -> np.ndarray:
    _, R0, r, t_end = _waypoint_splines(tr)
    return R0 @ so3_exp(r(np.clip(t, 0.0, t_end)))


def _waypoints_angular_velocity(tr: Trajectory, t: np.ndarray, out: np.ndarray) -> None:
    _, R0, r, t_end = _waypoint_splines(tr)
    tc = np.clip(t, 0.0, t_end)
    inside = (t >= 0.0) & (t <= t_end)
    w = R0 @ (_left_jacobian(r(tc)) @ r(tc, 1)[..., None])[..., 0]
    out[...] = np.where(inside[..., None], w, 0.0)


@dataclass(frozen=True)
class Kind:
    position: Fill  # target position [m]
    velocity: Fill  # its exact time derivative [m/s]
    rotation: Callable[[Trajectory, np.ndarray], np.ndarray] | None = None  # attitude (..., 3, 3); None: identity
    angular_velocity: Fill | None = None  # its exact rate [rad/s], inertial; None: zero


# trajectory.kind -> its functions (the TOML checker reads the names from here)
KINDS: dict[str, Kind] = {
    "hold": Kind(_hold_position, _at_rest),
    "circle": Kind(_circle_position, _circle_velocity),
    "sine": Kind(_sine_position, _sine_velocity),
    "transport": Kind(_transport_position, _transport_velocity, _transport_rotation, _transport_angular_velocity),
    "waypoints": Kind(_waypoints_position, _waypoints_velocity, _waypoints_rotation, _waypoints_angular_velocity),
}


_IDENTITY = np.eye(3)
_IDENTITY.setflags(write=False)
_UNIT_QUAT = np.array([1.0, 0.0, 0.0, 0.0])  # the identity's quaternion [w, x, y, z]
_UNIT_QUAT.setflags(write=False)


@dataclass(frozen=True)
class Reference:
    traj: Trajectory

    def _kind(self) -> Kind:
        if self.traj.kind not in KINDS:  # validated upstream; kept as a guard for direct use
            raise ValueError(f"unknown trajectory kind {self.traj.kind!r} (valid: {', '.join(KINDS)})")
        return KINDS[self.traj.kind]

    def position(self, t: float | np.ndarray) -> np.ndarray:
        """Desired target position(s) [m]: shape (3,) for scalar t, (K, 3) for an array."""
        t = np.asarray(t, dtype=float)
        out = np.zeros(t.shape + (3,))
        self._kind().position(self.traj, t, out)
        return out

    def velocity(self, t: float | np.ndarray) -> np.ndarray:
        """Desired target linear velocity [m/s], the exact derivative of position()."""
        t = np.asarray(t, dtype=float)
        out = np.zeros(t.shape + (3,))
        self._kind().velocity(self.traj, t, out)
        return out

    def rotation(self, t: float | np.ndarray) -> np.ndarray:
        """Desired target attitude(s): (3, 3) for scalar t, (K, 3, 3) for an array.

        The kind's turn (transport) applied, in the scenario's frame, to the fixed attitude
        `trajectory.attitude`; waypoints carry their own attitudes (attitude is zero there).
        """
        t = np.asarray(t, dtype=float)
        kind = self._kind()
        fixed = self._fixed_attitude()
        if kind.rotation is None:
            return fixed.copy() if t.ndim == 0 else np.broadcast_to(fixed, t.shape + (3, 3)).copy()
        turn = kind.rotation(self.traj, t)
        return turn if fixed is _IDENTITY else turn @ fixed

    def _fixed_attitude(self) -> np.ndarray:
        """exp([attitude]x); exactly the identity for the paper's (0, 0, 0)."""
        return so3_exp(np.asarray(self.traj.attitude, dtype=float)) if any(self.traj.attitude) else _IDENTITY

    def angular_velocity(self, t: float | np.ndarray) -> np.ndarray:
        """Desired target angular velocity [rad/s] (in the scenario's frame), the exact rate of rotation()."""
        t = np.asarray(t, dtype=float)
        out = np.zeros(t.shape + (3,))
        kind = self._kind()
        if kind.angular_velocity is not None:
            kind.angular_velocity(self.traj, t, out)
        return out

    def twist(self, t: float | np.ndarray) -> np.ndarray:
        """Desired target twist [v; w] (6,) or (K, 6) [m/s, rad/s]: velocity() and
        angular_velocity() filled into one array (the loop asks for one every step)."""
        t = np.asarray(t, dtype=float)
        out = np.zeros(t.shape + (6,))
        kind = self._kind()
        kind.velocity(self.traj, t, out[..., :3])
        if kind.angular_velocity is not None:
            kind.angular_velocity(self.traj, t, out[..., 3:])
        return out

    def quat_at(self, t: float | np.ndarray) -> np.ndarray:
        """Desired target attitude as a unit quaternion [w, x, y, z] (w >= 0)."""
        return self.quat_of(self.rotation(t), np.shape(t))

    def quat_of(self, R: np.ndarray, shape: tuple[int, ...] = ()) -> np.ndarray:
        """quat_at(t) from R = rotation(t) already computed (the loop has it): the same bits
        without a second rotation(); `shape` is t's (for the references that never turn)."""
        if self._kind().rotation is None and not any(self.traj.attitude):
            return _UNIT_QUAT.copy() if shape == () else np.broadcast_to(_UNIT_QUAT, shape + (4,)).copy()
        return mat_to_quat(R)


def make_reference(traj: Trajectory) -> Reference:
    """The reference a Trajectory record describes."""
    return Reference(traj)
