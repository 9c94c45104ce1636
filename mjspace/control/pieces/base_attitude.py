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
mink's default g = 0.95 suits a kinematic integrator; here the servos lag the command: on
circle_base_attitude (bound 0.1 rad, DAQP, before issue 14) the base overshot the bound by
0.94 mrad at g = 0.3 and 0.28 mrad at g = 0.1, hence the default 0.1 (a 100 ms approach).
With `base_attitude_weight` w > 0 the piece also adds the cost 1/2 w |omega_b|^2 through three
auxiliary variables omega (rows A_w thetadot - omega = 0), since the problem's Hessian is
diagonal. A bound set to its largest value (`base_rate_limit` = 10 rad/s, `base_rotation_limit`
= pi) leaves its rows unbounded. The kinematic plant (no servos) gets these rows alone.

**On the MuJoCo plant** the commanded rates are followed through the servos, which lag and
overshoot, so the rows are also taken where the controller's servo model (pieces/servo_lag.py)
says the plant goes if this command c is held one period and then dropped:

- the base rate A_w thetadot(j T) at the joint rates the model predicts j = RATE_PATH periods on,
  within the bound less RATE_MARGIN (where the free response, c = 0, already leaves that: no worse);
- the angle the servos still carry the base to (the heading |phi| + d|phi|/dthetadot L, L the
  joints' coast), damped at gain g as above;
- the angle on the way there, |phi| + d|phi|/dthetadot dtheta_j at the displacements the model
  predicts j = ANGLE_PATH periods on, each closing at most the fraction g of its room (none where
  there is none: c = 0 stays feasible). The closed chain's slow modes carry the angle past its
  heading and back: on circle_base_attitude with the heading row alone the angle went 0.22 mrad past
  the bound while the heading held it, a hump the model's path showed (its angle one period on
  errs by 1.8e-6 rad rms against the plant's).

**Offset-free** (the disturbance observer of offset-free MPC). Each prediction is affine in the
command, so the next step compares what the model predicts now for the same moment (at j = 1 the
measured value: the base rate from Eq. 4 at the measured joint rates, the plant's to 1.3e-6 rad/s,
and the measured angle) with what it predicted one period before at the command actually issued
(ServoLag.command); the difference, the bias, is added to this step's prediction for the same time
where it makes the bound tighter, unfiltered (it is smooth: lag-1 autocorrelation 0.996 a base-rate
component). Measured on circle_base_attitude: the base rate's one-period error 1.8e-4 rad/s rms,
one-sided for long stretches (what the linear servo model and A_w held over the period leave out:
the joint rates' error through A_w and A_w's own change, 3.2e-4 and 3.4e-4 rms, which partly
cancel; the plant's rate reached 1.008x its bound on it), 1.6e-5 after the correction; the
heading's 6.8e-6 rad a period on average (positive on 85 % of the steps), which at gain g would
hold the heading e / g = 7e-5 rad past its bound. What the observer cannot know is a new command's
own error: where the relaxed problem's command jumps (by up to 0.87 rad/s a period) the bias
jumps with it, by 7.9e-5 rad/s at the 99th percentile (3.2e-4 at worst; 8.7e-5 at worst where a
component was within 2 % of its bound): RATE_MARGIN keeps the rate rows 1e-4 rad/s (0.2 % of
circle_base_attitude's bound) inside for it.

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

__all__ = [
    "BaseAttitude",
    "base_rate_rows",
    "left_jacobian_inverse",
    "RATE_OFF",
    "ROTATION_OFF",
    "RATE_PATH",
    "ANGLE_PATH",
    "RATE_MARGIN",
]

RATE_OFF = 10.0  # [rad/s] base_rate_limit at (or above) which the rate rows are unbounded
ROTATION_OFF = math.pi  # [rad] base_rotation_limit at which the rotation row is unbounded
ANGLE_TINY = 1e-9  # [rad] below this angle the rotation row is left empty
RATE_PATH = (1, 2, 3, 5)  # periods on at which the plant's predicted base rate is bounded too
ANGLE_PATH = (1, 3, 8)  # periods on at which the plant's predicted angle is damped too
RATE_MARGIN = 1e-4  # [rad/s] the rate rows' margin: a new command's own error (module docstring)


def _steps(path: tuple[int, ...]) -> tuple[tuple[int, ...], list[int], list[int]]:
    """The times [periods] a path is computed at (its rows' and, one period before each, what the next
    step predicts for the same moment), where its rows' times sit in them, and where each row's time
    less one sits in [now] + them (0: now, the measured value)."""
    steps = tuple(sorted(set(path) | {j - 1 for j in path if j > 1}))
    return steps, [steps.index(j) for j in path], [steps.index(j - 1) + 1 if j > 1 else 0 for j in path]


RATE_STEPS, RATE_AT, RATE_BEFORE = _steps(RATE_PATH)
ANGLE_STEPS, ANGLE_AT, ANGLE_BEFORE = _steps(ANGLE_PATH)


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
        # offset-free: last step's predictions (affine in its command: the base rate at RATE_PATH, then the
        # angle at ANGLE_PATH and the heading, None without an angle row), and the bias measured against
        # them at this step: base rate (len(RATE_PATH), 3) [rad/s], angle (len(ANGLE_PATH),) [rad], heading [rad]
        self.predicted: tuple | None = None
        self._measured_at: object = None  # the ChainState the bias was measured at
        self.bias: tuple[np.ndarray, np.ndarray, float] = (
            np.zeros((len(RATE_PATH), 3)),
            np.zeros(len(ANGLE_PATH)),
            0.0,
        )

    def variables(self) -> dict[str, int]:
        return {"omega_b": 3} if self.weight > 0 else {}

    def rows(self) -> tuple[int, int]:
        return (3 if self.weight > 0 else 0), 4 + 3 * len(RATE_PATH) + len(ANGLE_PATH)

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
        r_path = rows.start + 4  # the rate path's rows, then the angle path's
        r_angle = r_path + 3 * len(RATE_PATH)
        qp.A_in[r_rate, cols] = A
        if self.rate_max < RATE_OFF:
            qp.l_in[r_rate], qp.u_in[r_rate] = -self.rate_max, self.rate_max
        phi = self.rotation(st.base_R)
        angle = float(np.linalg.norm(phi))
        if self.weight > 0:
            eq = qp.layout.eq[self.name]
            qp.A_eq[eq, cols] = A
            qp.A_eq[eq, qp.layout.var["omega_b"]] = -np.eye(3)
            qp.b_eq[eq] = 0.0
            qp.add_cost("omega_b", P_diag=np.full(3, self.weight))
        row = (phi / angle) @ left_jacobian_inverse(phi) @ A if angle > ANGLE_TINY else None
        servo = self.task.servo
        if servo is None or servo.gains is None or servo.rates is None:  # no servos: the plain dampers
            if row is not None:
                qp.A_in[r_rot, cols] = row
                if self.rot_max < ROTATION_OFF:
                    qp.u_in[r_rot] = self.gain * (self.rot_max - angle) / self.period
            return
        assert terms.theta is not None, "terms() sets the measured joint angles"
        T = self.period
        # the predicted paths (this command held one period, then zero): the base rate and the angle now
        # and at each time of _steps (affine in the command c: free + response c)
        free, resp = servo.rate_path(st, terms.theta, RATE_STEPS)
        w_free = np.concatenate([(A @ servo.rates)[None], free @ A.T])  # (1 + m, 3) [rad/s]
        w_resp = A @ resp  # (m, 3, n) [-]
        angle_path = None
        if row is not None and self.rot_max < ROTATION_OFF:
            moved, per_cmd = servo.path(st, terms.theta, ANGLE_STEPS)
            a_free = angle + np.concatenate([[0.0], moved @ row])  # (1 + m,) [rad]
            a_resp = per_cmd.transpose(0, 2, 1) @ row  # (m, n) [s]
            heading = angle + float(row @ servo.coast(st, terms.theta))  # where the servos carry the angle
            angle_path = (a_free, heading)
        if st is not self._measured_at:  # a new step (the relaxed problem's rows are the same step's)
            self._measured_at = st
            self.bias = self._bias(w_free, angle_path)
        rate_bias, angle_bias, heading_bias = self.bias
        if self.rate_max < RATE_OFF:
            # the plant's base rate there, plus the model's bias (where it makes the bound tighter), within
            # the bound less RATE_MARGIN; where the free response already leaves that, only no worse (c = 0
            # stays feasible)
            for i, s in enumerate(RATE_AT):
                r = slice(r_path + 3 * i, r_path + 3 + 3 * i)
                w0 = w_free[1 + s]
                qp.A_in[r, cols] = w_resp[s]
                qp.l_in[r] = np.minimum(-self.rate_max + RATE_MARGIN - w0 - np.minimum(rate_bias[i], 0.0), 0.0)
                qp.u_in[r] = np.maximum(self.rate_max - RATE_MARGIN - w0 - np.maximum(rate_bias[i], 0.0), 0.0)
        at_rate, at_angle = np.array(RATE_AT), np.array(ANGLE_AT)
        self.predicted = ((w_free[1 + at_rate], w_resp[at_rate]), None)  # for the next step's bias
        if row is None:
            return
        qp.A_in[r_rot, cols] = row
        if angle_path is not None:
            # the heading (y' = c): y + c T, and its bias, close at most the fraction g of the room
            qp.u_in[r_rot] = (self.gain * (self.rot_max - heading) - max(heading_bias, 0.0)) / T
            # the angle on the servos' way there, at each time of ANGLE_PATH likewise (where the bias
            # leaves no room, no worse: c = 0 stays feasible)
            for i, s in enumerate(ANGLE_AT):
                room = self.rot_max - a_free[1 + s]
                qp.A_in[r_angle + i, cols] = a_resp[s] / T
                qp.u_in[r_angle + i] = max(self.gain * room - max(angle_bias[i], 0.0), 0.0) / T
            self.predicted = (self.predicted[0], ((a_free[1 + at_angle], a_resp[at_angle]), (heading, row * T)))

    def _bias(
        self, w_free: np.ndarray, angle_path: tuple[np.ndarray, float] | None
    ) -> tuple[np.ndarray, np.ndarray, float]:
        """What the plant does beyond last step's predictions at the command it was then given (ServoLag.
        command): for each time j of RATE_PATH, the base rate the servo model predicts now for that moment
        (`w_free`: now, then RATE_STEPS; at j = 1 the base rate now, Eq. 4 at the measured joint rates)
        less what it predicted one period before, (m, 3) [rad/s]; the same for the angle at the times of
        ANGLE_PATH (m,) [rad] and for the heading [rad] (`angle_path`: the angle now, then at ANGLE_STEPS,
        and the heading). Zero at a run's first step, and for the angle where either step had none."""
        servo = self.task.servo
        rate, angle, heading = np.zeros((len(RATE_PATH), 3)), np.zeros(len(ANGLE_PATH)), 0.0
        if self.predicted is None or servo is None or servo.command is None:
            return rate, angle, heading
        c = servo.command
        (w0, W), before = self.predicted
        rate = w_free[RATE_BEFORE] - (w0 + W @ c)
        if before is not None and angle_path is not None:
            (a0, Aa), (h0, Ha) = before
            a_free, now = angle_path
            angle, heading = a_free[ANGLE_BEFORE] - (a0 + Aa @ c), now - (h0 + float(Ha @ c))
        return rate, angle, heading
