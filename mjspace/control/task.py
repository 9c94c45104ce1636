"""What every controller shares: the closed-chain task terms built from the measured state.

From the measured base pose and joint angles (nothing else from the plant) and the
reference, :class:`TaskModel` builds the pieces of the paper's Eqs. 17-22:

    J        task Jacobian (12 x n): the generalized Jacobian (inertial reference), or J_m
             (reference in the base frame: only the motion relative to the base is asked for)
    G        grasp matrix at the desired target attitude
    G_meas   grasp matrix at the measured target attitude (the pose end effector 0 implies):
             range(G_meas^T) holds the end-effector twists a welded (rigid) grasp can make
    rhs      G^T xdot_t^d + Lambda e, with e the end-effector pose error (position [m],
             rotation vector [rad]) towards the desired end-effector poses T_t^d tTe_i
    grad     the index's total rate gradient dm/dtheta - dm/dx_b H_bc^-1 H_mc (Eq. 21)

Controllers turn them into a joint-rate command. Near a singularity (smallest singular
value of J below `damping_threshold`) J J^T is damped by lambda^2 = threshold^2 - sigma^2,
and the damping is recorded.

Online path: every term comes from one :class:`~mjspace.model.evaluator.ChainEvaluator`
pass (kinematics, momentum and J once per step, shared with the gradient), and
``settings.gradient == "fast"`` takes the exact analytic gradient; ``"reference"`` keeps
the paper's 42 sequential central differences. sigma_min is sqrt(lambda_min(J J^T)).
``settings.evaluator == "compiled"`` (the default) runs that pass, the pose error, rhs,
m^s, H_bc and the exact gradient in one compiled call (:meth:`~mjspace.model.
compiled_evaluator.CompiledChainEvaluator.terms_state`, equal to the numpy lines to
round-off, tests/model/test_compiled_evaluator.py); ``"numpy"`` runs the numpy lines.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np
import numpy.typing as npt
from scipy.linalg import lapack

from ..model.evaluator import ChainEvaluator, ChainState
from ..model.kinematics import ChainModel
from ..model.lie import mat_to_quat
from ..model.manipulability import ManipulabilityModel, reference_gradient
from ..model.momentum import MomentumModel
from ..scenario.settings import ControllerSettings

if TYPE_CHECKING:
    from ..model.compiled_evaluator import CompiledChainEvaluator
    from .pieces.servo_lag import ServoLag

__all__ = ["TaskModel", "TaskTerms", "Command", "joint_range"]

_dpotrf, _dpotrs = lapack.dpotrf, lapack.dpotrs


@dataclass
class TaskTerms:
    J: np.ndarray  # (6N, n) task Jacobian
    G: np.ndarray  # (6, 6N) at the goal attitude
    G_meas: np.ndarray  # (6, 6N) at the measured target attitude (G itself when the rotation is free)
    rhs: np.ndarray  # (6N,) G^T xdot_d + Lambda e
    e: np.ndarray  # (6N,) end-effector pose error
    twist_des: np.ndarray  # (6,) desired target twist (inertial frame)
    M: np.ndarray  # (6, 6) manipulability matrix at the state
    mw: float
    ms: float
    m: float  # the controller's index value
    grad: np.ndarray | None  # (n,) total rate gradient of the index (None if not asked for)
    sigma_min: float  # smallest singular value of J
    damping: float  # lambda^2 added to J J^T in pseudoinverses (0: none)
    free_rotation: bool  # True when only the target position is tracked
    Hb: np.ndarray | None = field(repr=False, default=None)
    Hm: np.ndarray | None = field(repr=False, default=None)
    theta: np.ndarray | None = field(repr=False, default=None)  # (n,) the measured joint angles [rad]
    state: ChainState | None = field(repr=False, default=None)  # the analytical model's state they were taken at


@dataclass
class Command:
    thetadot: np.ndarray  # (n,) [rad/s]
    status: str  # "solved" | "relaxed" | "fallback" | "pinv"
    iterations: int = 0  # solver iterations, summed over this step's solves
    equality_miss: float = 0.0  # |J thetadot - rhs| (a free target rotation's share taken out)
    relaxed: bool = False
    slack: np.ndarray | None = None  # (6,) the target twist's miss s: J thetadot - rhs = G^T s + internal part
    solves: int = 0  # QP solves this step (0 for pi and gp)
    capped: int = 0  # of which stopped at the iteration cap
    failed: int = 0  # of which ended without a solution or an infeasibility verdict
    calls: str = ""  # each solve: "<problem> <verdict> <iterations>", e.g. "relaxed solved 35"


def joint_range(chain: ChainModel) -> tuple[np.ndarray, np.ndarray]:
    """(lower, upper) (n,) [rad]: every joint's range in the robot description, -inf/inf if none."""
    r = np.array([j.range for a in chain.robot.arms for j in a.joints], dtype=float).reshape(-1, 2)
    return r[:, 0].copy(), r[:, 1].copy()


class TaskModel:
    """Analytical closed-chain model the controllers see: built once, evaluated per step."""

    def __init__(
        self,
        chain: ChainModel,
        settings: ControllerSettings,
        include_target: bool = True,
        frame: str = "inertial",
        pose: str = "full",
    ):
        self.chain = chain
        self.settings = settings
        self.frame = frame
        self.free_rotation = pose == "position"
        self.momentum = MomentumModel(chain, include_target=include_target)
        self.rate_limit = np.full(chain.n, float(settings.rate_limit))
        self.manip = ManipulabilityModel(chain, self.momentum, self.rate_limit)
        self.w_diag = self.manip.w_diag
        self.gain = float(settings.feedback_gain)
        self.fast: CompiledChainEvaluator | None = None  # the compiled evaluator, if the settings ask for it
        if settings.evaluator == "compiled":
            from ..model.compiled_evaluator import CompiledChainEvaluator  # imports numba: only when asked for

            self.fast = CompiledChainEvaluator(chain, self.momentum, self.rate_limit)
        self.eval: ChainEvaluator = self.fast or ChainEvaluator(chain, self.momentum, self.rate_limit)
        self.joint_range = joint_range(chain)  # (lower, upper) (n,) [rad]
        self.clearance: Any = None  # the controller's geometry model (control.clearance), set by the factory
        self.servo: ServoLag | None = None  # the plant servos' model (pieces.servo_lag), set by the factory
        self._u: np.ndarray | None = None  # the last task direction
        self._G_key: bytes | None = None  # the last goal attitude, and its G
        self.last_state: ChainState | None = None  # the ChainState of the last terms() call

    def direction(self, twist_des: np.ndarray) -> np.ndarray:
        """Task direction u for m^s: the desired target twist, normalised (kept when it vanishes)."""
        nrm = math.sqrt(float(twist_des @ twist_des))
        u = self._u
        if nrm > 1e-12:
            u = twist_des / nrm
        if u is None:
            u = np.array([1.0, 0, 0, 0, 0, 0])
        self._u = u
        return u

    def terms(
        self,
        base_pos: npt.ArrayLike,
        base_R: npt.ArrayLike,
        theta: npt.ArrayLike,
        ref_pos: npt.ArrayLike,
        ref_R: npt.ArrayLike,
        ref_twist: npt.ArrayLike,
        need_gradient: bool = True,
    ) -> TaskTerms:
        """All task terms at the measured state for a reference pose/twist (in the scenario's frame)."""
        s = self.settings
        ev, fast = self.eval, self.fast
        base_pos = np.asarray(base_pos, dtype=float)
        base_R = np.asarray(base_R, dtype=float)
        theta = np.asarray(theta, dtype=float)
        ref_twist = np.asarray(ref_twist, dtype=float)
        if self.frame == "base":
            # Reference relative to the base: map it through the current base pose; the
            # relative motion of the end effectors is J_m thetadot.
            ref_pos = base_pos + base_R @ ref_pos
            ref_R = base_R @ ref_R
            ref_twist = np.concatenate([base_R @ ref_twist[:3], base_R @ ref_twist[3:]])
        u = self.direction(ref_twist)
        exact = need_gradient and s.gradient == "fast"
        if fast is not None:
            st, R_goal, e, rhs, ms, Hb, Hm, grad = fast.terms_state(
                base_pos, base_R, theta, ref_pos, ref_R, self.free_rotation, ref_twist, self.gain, u, s.index, exact
            )  # fmt: skip
            G = self._goal_grasp(R_goal)
            mw = fast.index_w_of(st)
        else:
            st = ev.state(base_pos, base_R, theta)
            R_goal = st.target_R if self.free_rotation else np.asarray(ref_R, dtype=float)
            G = self._goal_grasp(R_goal)
            p_des, R_des = ev.desired_ee(ref_pos, R_goal)
            e = ev.pose_error(st, p_des, R_des)
            rhs = G.T @ ref_twist + self.gain * e
            mw, ms = ev.index_w(ev.manipulability(st)), ev.index_s(st.M, u)
            Hb, Hm = ev.momentum_matrices(st)
            grad = ev.rate_gradient(st, s.index, u)[1] if exact else None
        self.last_state = st
        G_meas = G if self.free_rotation else self._measured_grasp(st.target_R)
        J = ev.joint_jacobian(st) if self.frame == "base" else st.J
        M = st.M
        m = mw if s.index == "mw" else ms
        if need_gradient and s.gradient == "reference":
            grad = self.reference_rate_gradient(base_pos, base_R, theta, Hb, Hm, u)
        if grad is not None and s.normalize_gradient and m > 0:
            grad = grad / m
        if J is not st.J:
            lam = ev.sigma_min_sq(J @ J.T)
        else:
            lam = fast.sigma_min_sq_of(st) if fast is not None else ev.sigma_min_sq(st.JJt)
        sigma_min = math.sqrt(lam)  # (IEEE sqrt: the same double as np.sqrt)
        thr = float(s.damping_threshold)
        damping = thr**2 - lam if sigma_min < thr else 0.0
        return TaskTerms(
            J=J,
            G=G,
            G_meas=G_meas,
            rhs=rhs,
            e=e,
            twist_des=ref_twist,
            M=M,
            mw=mw,
            ms=ms,
            m=m,
            grad=grad,
            sigma_min=sigma_min,
            damping=damping,
            free_rotation=self.free_rotation,
            Hb=Hb,
            Hm=Hm,
            theta=theta,
            state=st,
        )

    def _goal_grasp(self, R_goal: np.ndarray) -> np.ndarray:
        """G (6, 6N) at the goal attitude, cached while the goal attitude does not change."""
        key = R_goal.tobytes()
        if key != self._G_key:
            self._G = np.ascontiguousarray(self.eval.grasp_transpose(R_goal).T)
            self._G.flags.writeable = False
            self._G_key = key
        return self._G

    def _measured_grasp(self, target_R: np.ndarray) -> np.ndarray:
        """G (6, 6N) at the measured target attitude (new every step: the target turns)."""
        G = np.ascontiguousarray(self.eval.grasp_transpose(target_R).T)
        G.flags.writeable = False
        return G

    def closure_error(self, terms: TaskTerms) -> np.ndarray:
        """e_c (6N,): each end effector's pose error [m, rad] (pose_error's convention) against the pose the
        grasp puts it at on the target pose its state implies (end effector 0's): the closed chain's own
        error, which a welded grasp keeps near 0 (0 for end effector 0 by construction)."""
        st, ev = terms.state, self.eval
        assert st is not None, "terms() sets the state"
        p, R = ev.desired_ee(st.target_p, st.target_R)
        return ev.pose_error(st, p, R)

    def reference_rate_gradient(
        self, base_pos: np.ndarray, base_R: np.ndarray, theta: np.ndarray, Hb: np.ndarray, Hm: np.ndarray, u: np.ndarray
    ) -> np.ndarray:
        """dm/dtheta - dm/dx_b H_bc^-1 H_mc (n,) by the paper's 42 sequential central differences."""
        s = self.settings
        _, g_xb, g_th = reference_gradient(
            self.manip, base_pos, mat_to_quat(base_R), theta, s.index, u, s.gradient_step
        )
        return g_th - g_xb @ np.linalg.solve(Hb, Hm)

    def pinv(self, terms: TaskTerms) -> np.ndarray:
        """Damped right pseudoinverse of J (n, 6N), honouring a free target rotation."""
        J = terms.J
        if terms.free_rotation:
            J = self.free_rotation_projector(terms) @ J
            U, S, Vt = np.linalg.svd(J, full_matrices=False)
            keep = S > 1e-9 * S[0]
            Sinv = np.where(keep, S / (S**2 + terms.damping), 0.0)
            return (Vt.T * Sinv) @ U.T @ self.free_rotation_projector(terms)
        JJt = J @ J.T
        if terms.damping:
            JJt[np.diag_indices_from(JJt)] += terms.damping
        L, info = _dpotrf(JJt, lower=1)
        if info:
            return J.T @ np.linalg.inv(JJt)
        return _dpotrs(L, J, lower=1)[0].T  # J^T (J J^T)^-1

    @staticmethod
    def free_rotation_projector(terms: TaskTerms) -> np.ndarray:
        """Projector onto the complement of the end-effector motions a target rotation causes."""
        Gw = terms.G[3:, :]  # rows of G for the target's angular velocity: G^T w part is Gw^T
        B = Gw.T  # (6N, 3)
        return np.eye(B.shape[0]) - B @ np.linalg.solve(B.T @ B, B.T)
