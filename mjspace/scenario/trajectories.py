"""Target references with analytic twists (the paper's Sec. 4 and two paths with attitude), vectorised over time.

Each reference gives, at time t [s], the desired target position [m], attitude (rotation
matrix, target -> scenario frame) and twist [v; w] [m/s, rad/s] in the frame the scenario
names (inertial by default; see controllers for the base-frame reading). Kinds:

- ``hold``, ``circle``, ``sine``: the paper's; the attitude stays the identity (q_t = [1, 0, 0, 0]).
- ``transport``: from ``start`` [m] with the attitude as grasped (the identity), move by
  ``displacement`` [m] while turning by the rotation vector ``rotation`` [rad] (both in the
  scenario's frame) over ``duration``, with quintic time scaling s(tau) = 10 tau^3 - 15 tau^4
  + 6 tau^5: at rest (zero velocity and acceleration) at both ends.
  p(t) = start + s displacement, R(t) = exp(s [rotation]x), w = sdot rotation.
- ``waypoints``: target poses at given times, the first at t = 0. Position by a clamped
  cubic spline (C2, zero velocity at the first and last waypoint); attitude by a clamped
  cubic spline of the rotation vector relative to the first attitude, R(t) = R_0 exp([r(t)]x)
  (C2 on SO(3); every waypoint within 180 deg of the first), w = R_0 J_l(r) rdot with J_l the
  left Jacobian of SO(3). The pose holds after the last waypoint.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.interpolate import CubicSpline

from ..model.lie import mat_to_quat_batch, quat_to_mat, skew, so3_exp, so3_log
from .settings import Trajectory

__all__ = ["Reference", "make_reference", "KINDS"]

KINDS = ("hold", "circle", "sine", "transport", "waypoints")


def _quintic(tau: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """s(tau) and ds/dtau of the quintic rest-to-rest time scaling, tau clipped to [0, 1]."""
    tau = np.clip(tau, 0.0, 1.0)
    return tau**3 * (10 - 15 * tau + 6 * tau**2), 30 * tau**2 * (1 - tau) ** 2


def _left_jacobian(r: np.ndarray) -> np.ndarray:
    """J_l(r) (..., 3, 3) of SO(3): d/dt exp([r]x) = [J_l(r) rdot]x exp([r]x)."""
    th = np.linalg.norm(r, axis=-1)[..., None, None]
    K = skew(r)
    small = th < 1e-6
    ts = np.where(small, 1.0, th)
    a = np.where(small, 0.5 - th**2 / 24.0, (1.0 - np.cos(ts)) / ts**2)
    b = np.where(small, 1.0 / 6.0 - th**2 / 120.0, (ts - np.sin(ts)) / ts**3)
    return np.eye(3) + a * K + b * (K @ K)


@dataclass(frozen=True)
class Reference:
    traj: Trajectory
    _splines: tuple = field(default=(), compare=False, repr=False)

    def position(self, t) -> np.ndarray:
        """Desired target position(s) [m]: shape (3,) for scalar t, (K, 3) for an array."""
        t = np.asarray(t, dtype=float)
        tr = self.traj
        out = np.zeros(t.shape + (3,))
        if tr.kind == "hold":
            out[...] = tr.position
        elif tr.kind == "circle":
            w = 2 * np.pi / tr.period
            out[..., 0] = tr.center[0] + tr.radius * np.cos(w * t)
            out[..., 1] = tr.center[1] + tr.radius * np.sin(w * t)
            out[..., 2] = tr.center[2]
        elif tr.kind == "sine":
            w = 2 * np.pi / tr.period
            out[..., 0] = tr.start[0] + tr.speed * t
            out[..., 1] = tr.start[1] + tr.amplitude * np.sin(w * t)
            out[..., 2] = tr.start[2]
        elif tr.kind == "transport":
            s, _ = _quintic(t / tr.duration)
            out[...] = np.asarray(tr.start) + s[..., None] * np.asarray(tr.displacement)
        elif tr.kind == "waypoints":
            pos, _, t_end = self._splines
            out[...] = pos(np.clip(t, 0.0, t_end))
        else:  # validated upstream; kept as a guard for direct use
            raise ValueError(f"unknown trajectory kind {tr.kind!r} (valid: {', '.join(KINDS)})")
        return out

    def velocity(self, t) -> np.ndarray:
        """Desired target linear velocity [m/s], the exact derivative of position()."""
        t = np.asarray(t, dtype=float)
        tr = self.traj
        out = np.zeros(t.shape + (3,))
        if tr.kind == "circle":
            w = 2 * np.pi / tr.period
            out[..., 0] = -tr.radius * w * np.sin(w * t)
            out[..., 1] = tr.radius * w * np.cos(w * t)
        elif tr.kind == "sine":
            w = 2 * np.pi / tr.period
            out[..., 0] = tr.speed
            out[..., 1] = tr.amplitude * w * np.cos(w * t)
        elif tr.kind == "transport":
            _, ds = _quintic(t / tr.duration)
            out[...] = (ds / tr.duration)[..., None] * np.asarray(tr.displacement)
        elif tr.kind == "waypoints":
            pos, _, t_end = self._splines
            inside = (t >= 0.0) & (t <= t_end)
            out[...] = np.where(inside[..., None], pos(np.clip(t, 0.0, t_end), 1), 0.0)
        return out

    def rotation(self, t) -> np.ndarray:
        """Desired target attitude(s): (3, 3) for scalar t, (K, 3, 3) for an array."""
        t = np.asarray(t, dtype=float)
        tr = self.traj
        if tr.kind == "transport":
            s, _ = _quintic(t / tr.duration)
            return so3_exp(s[..., None] * np.asarray(tr.rotation))
        if tr.kind == "waypoints":
            _, rot, t_end = self._splines
            R0, r = rot
            return R0 @ so3_exp(r(np.clip(t, 0.0, t_end)))
        return np.broadcast_to(np.eye(3), t.shape + (3, 3)).copy()

    def angular_velocity(self, t) -> np.ndarray:
        """Desired target angular velocity [rad/s] (inertial, i.e. the scenario's frame), exact."""
        t = np.asarray(t, dtype=float)
        tr = self.traj
        out = np.zeros(t.shape + (3,))
        if tr.kind == "transport":
            _, ds = _quintic(t / tr.duration)
            out[...] = (ds / tr.duration)[..., None] * np.asarray(tr.rotation)
        elif tr.kind == "waypoints":
            _, (R0, r), t_end = self._splines
            tc = np.clip(t, 0.0, t_end)
            inside = (t >= 0.0) & (t <= t_end)
            w = R0 @ (_left_jacobian(r(tc)) @ r(tc, 1)[..., None])[..., 0]
            out[...] = np.where(inside[..., None], w, 0.0)
        return out

    def twist(self, t) -> np.ndarray:
        """Desired target twist [v; w] (6,) or (K, 6) [m/s, rad/s]."""
        return np.concatenate([self.velocity(t), self.angular_velocity(t)], axis=-1)

    def quat_at(self, t) -> np.ndarray:
        """Desired target attitude as a unit quaternion [w, x, y, z] (w >= 0)."""
        if self.traj.kind in ("transport", "waypoints"):
            return mat_to_quat_batch(self.rotation(t))
        return np.broadcast_to(np.array([1.0, 0.0, 0.0, 0.0]), np.shape(t) + (4,)).copy()


def make_reference(traj: Trajectory) -> Reference:
    if traj.kind != "waypoints":
        return Reference(traj)
    wp = traj.waypoints
    times = np.array([w["t"] for w in wp], dtype=float)
    P = np.array([w["pos"] for w in wp], dtype=float)
    Rs = quat_to_mat(np.array([w["quat"] for w in wp], dtype=float))
    R0 = Rs[0]
    r = so3_log(R0.T[None] @ Rs)  # rotation vectors relative to the first attitude (|r| < pi)
    pos = CubicSpline(times, P, axis=0, bc_type="clamped")
    rot = CubicSpline(times, r, axis=0, bc_type="clamped")
    return Reference(traj, (pos, (R0, rot), float(times[-1])))
