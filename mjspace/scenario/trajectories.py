"""Target references with analytic twists (the paper's Sec. 4), vectorised over time.

Each reference gives, at time t [s], the desired target position [m], attitude (identity:
the paper fixes q_t = [1, 0, 0, 0]) and twist [v; w] [m/s, rad/s] in the frame the
scenario names (inertial by default; see controllers for the base-frame reading).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .settings import Trajectory

__all__ = ["Reference", "make_reference"]


@dataclass(frozen=True)
class Reference:
    traj: Trajectory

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
        else:  # validated upstream; kept as a guard for direct use
            raise ValueError(f"unknown trajectory kind {tr.kind!r} (valid: hold, circle, sine)")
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
        return out

    def twist(self, t) -> np.ndarray:
        """Desired target twist [v; w] (6,) [m/s, rad/s]; attitude is fixed, so w = 0."""
        return np.concatenate([self.velocity(t), np.zeros(np.shape(t) + (3,))], axis=-1)

    @property
    def quat(self) -> np.ndarray:
        return np.array([1.0, 0.0, 0.0, 0.0])


def make_reference(traj: Trajectory) -> Reference:
    return Reference(traj)
