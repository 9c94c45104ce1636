"""The controller's model of the plant's joint-rate servos, for the dampers of the limit pieces.

The MuJoCo plant drives each joint through a first-order command filter (time constant t_f,
the MJCF's ``dynprm``) and a first-order rate servo (time constant t_s = kv / apparent inertia,
`plant.servo_time_constant`, mjspace.sim.mjcf): a' = (c - a) / t_f, thetadot' = (a - thetadot) / t_s
per joint, c the commanded rate held over the control period T, a the filter's output. The
servo lags the command (a step's response reaches 40 % of it after one 10 ms period), so a
damper that bounds c T lets the joint coast past the bound. Measured on circle_clearance: a
pair held at its margin kept closing at 4-5 mm/s for 0.5 s with every command exactly on its
row (issue 15).

What this model gives the dampers: the **coast** L = t_s thetadot + t_f a [rad] per joint, the
angle each joint still turns if its command dropped to zero now (the integral of the decaying
response), and with it y = theta + L, the angle the joint is heading for. Differentiating,
y' = thetadot + (a - thetadot) + (c - a) = c exactly, and theta is y through the unit-gain
low-pass 1 / ((1 + t_s s)(1 + t_f s)), whose impulse response is positive: theta is a weighted
mean of y's past values. A damper that keeps y within a bound (y_{k+1} = y_k + c T) therefore
keeps theta within it, and so for any quantity x(theta) with rate A thetadot through its
linearisation y_x = x + A L.

The joint rates are measured (the plant's joint velocity sensors, fed in by the loop with
:meth:`ServoLag.measure`); the filter's state a is the controller's own: it knows every command
it issued (:meth:`ServoLag.commanded`), and the filter is linear (measured: the model's a
equals the plant's MuJoCo ``act`` to 2.6e-8 rad/s over circle_clearance). The closed chain
couples the joints (the welds), which this per-joint model leaves out: over circle_clearance
y_{k+1} - y_k - c T is 1.6e-4 rad rms per joint (c T: 2.9e-3 rad rms).

A plant without servos (the kinematic plant: commands integrated exactly) has t_s = t_f = 0:
L = 0 and the dampers are the plain ones.
"""

from __future__ import annotations

import numpy as np

__all__ = ["ServoLag"]


class ServoLag:
    """Per-joint command filter and rate servo: the state the dampers predict the plant from.

    period T [s] (the control period); servo t_s [s] (every joint's servo time constant);
    command_filter t_f (n,) [s] (each joint's filter, 0: none).
    """

    def __init__(self, period: float, servo: float, command_filter: np.ndarray):
        self.period = float(period)
        self.servo = float(servo)
        self.command_filter = np.asarray(command_filter, dtype=float)
        if self.servo < 0 or np.any(self.command_filter < 0) or self.period <= 0:
            raise ValueError("servo time constants must be >= 0 s and the period > 0 s")
        # each joint's filter output decays by this factor over one period (0: no filter)
        with np.errstate(divide="ignore"):
            self._filter_decay = np.where(self.command_filter > 0, np.exp(-self.period / self.command_filter), 0.0)
        self.rates: np.ndarray | None = None  # (n,) the measured joint rates [rad/s] at this step
        self.filtered: np.ndarray | None = None  # (n,) the filter outputs a [rad/s] at this step

    def reset(self) -> None:
        """Forget the state: the next measurement is a run's first."""
        self.rates = self.filtered = None

    def measure(self, thetadot: np.ndarray) -> None:
        """The joint rates [rad/s] measured at this control step. At the first, the filters are taken
        as settled on them (the plant starts so: mjspace.sim.plant.Plant.reset)."""
        self.rates = np.array(thetadot, dtype=float)
        if self.filtered is None:
            self.filtered = self.rates.copy()

    def commanded(self, thetadot_cmd: np.ndarray) -> None:
        """The command [rad/s] issued at this step, held over the period: the filters' state at the next."""
        if self.filtered is None:
            return
        c = np.asarray(thetadot_cmd, dtype=float)
        self.filtered = c + (self.filtered - c) * self._filter_decay

    def coast(self) -> np.ndarray:
        """L (n,) [rad]: the angle each joint still turns if its command dropped to zero now
        (t_s thetadot + t_f a); zero before the first measurement."""
        if self.rates is None or self.filtered is None:
            return np.zeros(self.command_filter.shape)
        return self.servo * self.rates + self.command_filter * self.filtered
