"""The base's attitude: a bound on its angular rate, a damper on its rotation, a weighted cost.

With zero momentum the base twist is linear in the joint rates (Eq. 4): xdot_b = -H_bc^-1
H_mc thetadot, so the base's angular velocity (inertial frame) is omega_b = A_w thetadot with
A_w the last three rows of -H_bc^-1 H_mc (the controller's momentum model). This piece adds

    rate bound      -w_max <= A_w thetadot <= w_max             each inertial component [rad/s]
    rotation damper  phi_hat^T J_l(phi)^-1 A_w thetadot <= g (phi_max - |phi|) / T

with phi = log(R_b R_b0^T) the rotation vector [rad] of the base since the controller's
first step (inertial frame), |phi| the angle it has turned, phi_hat = phi / |phi|,
phidot = J_l(phi)^-1 omega_b (J_l: SO(3)'s left Jacobian), so the row is d|phi|/dt; T the
control period and g = `base_rotation_gain` in (0, 1]: the velocity damper of mink's
ConfigurationLimit and CollisionAvoidanceLimit, which lets the angle close at most the
fraction g of its remaining room per period, and asks for a return once past the bound (if
the rate limits cannot give it, the QP fails and the step falls back: counted as `fallback`).
mink's default g = 0.95 suits a kinematic integrator; here the servos lag the command. On
circle_base_attitude (bound 0.1 rad) the base overshot the bound by 0.94 mrad at g = 0.3 and
0.28 mrad at g = 0.1 (with the return clipped to zero: 3.1, 2.8, 2.2 and 0.69 mrad at g =
0.95, 0.5, 0.25, 0.1; DAQP, before issue 14's relaxed problem; with it and OSQP 0.40 mrad at
0.1, 0.37 mrad with its rows at the measured grasp), hence the default 0.1: a 100 ms approach, ten servo time constants.
The rate bound holds for the commanded rates; the plant's follow them through the servos,
which lag and overshoot (as the joint rates overshoot the rate limit): with the controller's
servo model (pieces/servo_lag.py, the MuJoCo plant) the piece also bounds the base rate A_w
thetadot(j T) at the joint rates the model predicts j = 1, 2, 3 and 5 periods on if this
command is held one period and then dropped (where that free response already leaves the bound:
no further), and the rotation damper bounds the angle the servos still carry the base to, |phi|
+ d|phi|/dthetadot L (L the joints' coast). On circle_base_attitude the plant's base rate went
from 1.15x its bound to 1.008x and the angle from 0.37 to 0.22 mrad past its bound. With `base_attitude_weight`
w > 0 the piece also adds the cost
1/2 w |omega_b|^2 through three auxiliary variables omega (rows A_w thetadot - omega = 0),
since the problem's Hessian is diagonal. A bound set to its largest value
(`base_rate_limit` = 10 rad/s, `base_rotation_limit` = pi) leaves its rows unbounded.

The rows are exact for the controller's model at the measured state; the plant's base
follows them to the model's and the servos' accuracy (the rows are tested against finite
differences of the model, the closed loop against the plant).
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from ...model.lie import skew, so3_log
from .base import THETADOT, Piece, register

if TYPE_CHECKING:
    from ..problem import QPProblem
    from ..task import TaskModel, TaskTerms

__all__ = ["BaseAttitude", "base_rate_rows", "left_jacobian_inverse", "RATE_OFF", "ROTATION_OFF", "RATE_PATH"]

RATE_OFF = 10.0  # [rad/s] base_rate_limit at (or above) which the rate rows are unbounded
ROTATION_OFF = math.pi  # [rad] base_rotation_limit at which the rotation row is unbounded
ANGLE_TINY = 1e-9  # [rad] below this angle the rotation row is left empty
RATE_PATH = (1, 2, 3, 5)  # periods on at which the plant's predicted base rate is bounded too


def base_rate_rows(terms: TaskTerms) -> np.ndarray:
    """A_w (3, n): the base's angular velocity [rad/s] per joint rate, inertial frame (Eq. 4)."""
    assert terms.Hb is not None and terms.Hm is not None
    return -np.linalg.solve(terms.Hb, terms.Hm)[3:]


def left_jacobian_inverse(phi: np.ndarray) -> np.ndarray:
    """J_l(phi)^-1 (3, 3): phidot = J_l^-1 omega for R = exp([phi]x) R_0, omega in the fixed frame."""
    a = float(np.linalg.norm(phi))
    K = skew(phi)
    if a < 1e-6:  # series: 1/a^2 - (1 + cos a) / (2 a sin a) -> 1/12
        c = 1.0 / 12.0
    else:
        c = 1.0 / a**2 - (1.0 + math.cos(a)) / (2.0 * a * math.sin(a))
    return np.eye(3) - 0.5 * K + c * (K @ K)


@register
class BaseAttitude(Piece):
    name = "base_attitude"
    reads_servo_model = True

    def __init__(self, task: TaskModel):
        super().__init__(task)
        s = task.settings
        self.rate_max = float(s.base_rate_limit)  # [rad/s]
        self.rot_max = float(s.base_rotation_limit)  # [rad]
        self.gain = float(s.base_rotation_gain)  # [-]
        self.weight = float(s.base_attitude_weight)  # [s/rad], the unit of the rate regularisation W
        self.period = float(s.control_period)  # [s]
        self.R0: np.ndarray | None = None  # the base attitude at the first step

    def variables(self) -> dict[str, int]:
        return {"omega_b": 3} if self.weight > 0 else {}

    def rows(self) -> tuple[int, int]:
        return (3 if self.weight > 0 else 0), 4 + 3 * len(RATE_PATH)

    def rotation(self, base_R: np.ndarray) -> np.ndarray:
        """phi (3,) [rad]: the base's rotation vector since the first step, inertial frame."""
        if self.R0 is None:
            self.R0 = np.array(base_R, dtype=float)
        return so3_log(np.asarray(base_R) @ self.R0.T)

    def contribute(self, terms: TaskTerms, qp: QPProblem) -> None:
        st = self.task.last_state
        assert st is not None, "terms() sets the state the rows are taken at"
        A = base_rate_rows(terms)
        rows, cols = qp.layout.ineq[self.name], qp.layout.var[THETADOT]
        r_rate, r_rot = slice(rows.start, rows.start + 3), rows.start + 3
        qp.A_in[r_rate, cols] = A
        if self.rate_max < RATE_OFF:
            qp.l_in[r_rate], qp.u_in[r_rate] = -self.rate_max, self.rate_max
        phi = self.rotation(st.base_R)
        angle = float(np.linalg.norm(phi))
        if angle > ANGLE_TINY:  # at the start d|phi|/dt has no direction, and the bound is far
            row = (phi / angle) @ left_jacobian_inverse(phi) @ A
            qp.A_in[r_rot, cols] = row
            if self.rot_max < ROTATION_OFF:
                servo = self.task.servo
                heading = angle
                if servo is not None and servo.gains is not None and servo.rates is not None:
                    assert terms.theta is not None, "terms() sets the measured joint angles"
                    heading += float(row @ servo.coast(st, terms.theta))  # where the servos carry the angle
                qp.u_in[r_rot] = self.gain * (self.rot_max - heading) / self.period
        servo = self.task.servo
        if self.rate_max < RATE_OFF and servo is not None and servo.gains is not None and servo.rates is not None:
            # the plant's base rate where the servos carry the joints (command held one period, then zero);
            # where the free response already leaves the bound, only no worse (c = 0 stays feasible)
            assert terms.theta is not None, "terms() sets the measured joint angles"
            free, resp = servo.rate_path(st, terms.theta, RATE_PATH)
            for i in range(len(RATE_PATH)):
                r = slice(rows.start + 4 + 3 * i, rows.start + 7 + 3 * i)
                w0 = A @ free[i]
                qp.A_in[r, cols] = A @ resp[i]
                qp.l_in[r] = np.minimum(-self.rate_max - w0, 0.0)
                qp.u_in[r] = np.maximum(self.rate_max - w0, 0.0)
        if self.weight > 0:
            eq = qp.layout.eq[self.name]
            qp.A_eq[eq, cols] = A
            qp.A_eq[eq, qp.layout.var["omega_b"]] = -np.eye(3)
            qp.b_eq[eq] = 0.0
            qp.add_cost("omega_b", P_diag=np.full(3, self.weight))
