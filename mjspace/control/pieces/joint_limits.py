"""Joint position limits: the velocity damper of mink's ConfigurationLimit, as joint-rate bounds.

Each joint j stays inside its range [lo_j + m, hi_j - m] (the robot's range, shrunk by the
margin m = `joint_limit_margin` [rad]) when over the next control period T the angle it is
heading for, y_j = theta_j + L_j, closes at most the fraction g = `joint_limit_gain` in (0, 1]
of its remaining room:

    g (lo_j + m - y_j) / T - delta_j  <=  thetadot_j  <=  g (hi_j - m - y_j) / T - delta_j

L is the joints' coast, the angle the lagging servos of the closed chain still turn if the
command dropped to zero, and delta the heading's drift (:mod:`.servo_lag`; both 0 without
servos): y' = thetadot_cmd + delta, so keeping y inside keeps the plant's joint inside (measured
on self_motion_limits: 3.5e-8 rad inside; the damper on theta alone let the servo carry
right/joint7 4.2e-6 rad past -2.5 rad, the per-joint servo model 2.0e-6 rad). In the
QP the bounds are clipped into the rate limit [-r, r], so they never cross each other or the
rate limit's and the QP stays feasible (a joint found outside its range is driven back at
most at r). g = 0.1 is the default (a 100 ms approach), as for the base's rotation
(pieces/base_attitude.py).

For the closed-form baselines (pseudoinverse, gradient projection) the same bounds are met by
joint clamping (:meth:`rate_bounds`; :mod:`mjspace.control.closed_form`): a joint whose rate
would leave them is held at the bound and the task is re-solved with the other joints.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from .base import THETADOT, Piece, register

if TYPE_CHECKING:
    from ..problem import QPProblem
    from ..task import TaskModel, TaskTerms

__all__ = ["JointPositionLimit", "range_margin"]


def range_margin(theta: np.ndarray, lower: np.ndarray, upper: np.ndarray) -> np.ndarray:
    """Each joint's distance [rad] to the nearer end of its range (negative: outside it)."""
    return np.minimum(theta - lower, upper - theta)


@register
class JointPositionLimit(Piece):
    name = "joint_limits"
    reads_servo_model = True

    def __init__(self, task: TaskModel):
        super().__init__(task)
        s = task.settings
        margin = float(s.joint_limit_margin)
        lower, upper = task.joint_range
        if np.any(upper - lower <= 2 * margin):
            raise ValueError(f"joint_limit_margin {margin} rad leaves no range for some joint")
        self.lower, self.upper = lower + margin, upper - margin  # (n,) [rad]
        self.k = float(s.joint_limit_gain) / float(s.control_period)  # [1/s]

    def rate_bounds(self, terms: TaskTerms) -> tuple[np.ndarray, np.ndarray]:
        """(lower, upper) (n,) [rad/s]: the damper's joint-rate bounds at the state of `terms` (the
        closed-form baselines know no rate limit, so nothing is clipped here)."""
        assert terms.theta is not None
        servo, st = self.task.servo, self.task.last_state
        if servo is None or st is None:
            return self.k * (self.lower - terms.theta), self.k * (self.upper - terms.theta)
        y, drift = terms.theta + servo.coast(st, terms.theta), servo.drift(st, terms.theta)
        return self.k * (self.lower - y) - drift, self.k * (self.upper - y) - drift

    def contribute(self, terms: TaskTerms, qp: QPProblem) -> None:
        r = self.task.rate_limit
        lo, hi = self.rate_bounds(terms)
        qp.bound(THETADOT, np.clip(lo, -r, r), np.clip(hi, -r, r))
