"""Target references with analytic twists (the paper's Sec. 4), vectorised over time.

Each reference gives, at time t [s], the desired target position [m], attitude (identity:
the paper fixes q_t = [1, 0, 0, 0]) and twist [v; w] [m/s, rad/s] in the frame the
scenario names (inertial by default; see mjspace.control.task for the base-frame reading).

A trajectory kind is one entry of KINDS: a function filling the positions and one filling
their exact derivative, both reading their parameters from the Trajectory record. To add
a kind: its two functions and its entry here, its parameters in scenario/settings.py's
Trajectory and their ranges in scenario/toml_io.py.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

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


@dataclass(frozen=True)
class Kind:
    position: Fill  # target position [m]
    velocity: Fill  # its exact time derivative [m/s]


# trajectory.kind -> its functions (the TOML checker reads the names from here)
KINDS: dict[str, Kind] = {
    "hold": Kind(_hold_position, _at_rest),
    "circle": Kind(_circle_position, _circle_velocity),
    "sine": Kind(_sine_position, _sine_velocity),
}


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

    def twist(self, t: float | np.ndarray) -> np.ndarray:
        """Desired target twist [v; w] (6,) [m/s, rad/s]; attitude is fixed, so w = 0."""
        return np.concatenate([self.velocity(t), np.zeros(np.shape(t) + (3,))], axis=-1)

    @property
    def quat(self) -> np.ndarray:
        """Desired target attitude [w, x, y, z]: the identity, as in the paper."""
        return np.array([1.0, 0.0, 0.0, 0.0])


def make_reference(traj: Trajectory) -> Reference:
    """The reference a Trajectory record describes."""
    return Reference(traj)
