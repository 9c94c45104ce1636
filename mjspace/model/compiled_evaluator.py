"""ChainEvaluator with its per-step arithmetic compiled (numba, :mod:`.compiled_kernels`).

The same constants, the same ChainState, the same public methods; only :meth:`state`
(kinematics, composite inertias, J, G^T, and M with its factors, all in one compiled call)
and :meth:`gradient` run compiled. Where a factorisation fails (a singular J J^T, an
indefinite M for m^w) the numpy path of :class:`~.evaluator.ChainEvaluator` answers, so
the two never differ in how they treat degenerate states. Agreement with the numpy path
and with the batched reference model: tests/model/test_compiled_evaluator.py.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import numpy.typing as npt

from . import compiled_kernels as ck
from .evaluator import ChainEvaluator, ChainState
from .kinematics import ChainModel
from .momentum import MomentumModel

__all__ = ["CompiledChainEvaluator", "CompiledChainState"]

# numba's Dispatcher is typed as taking no arguments; the kernels' own signatures are in compiled_kernels
chain_state: Any = ck.chain_state
chain_gradient: Any = ck.chain_gradient
pose_terms: Any = ck.pose_terms


class CompiledChainState(ChainState):
    """ChainState with m^w and the smallest eigenvalue of J J^T, computed with the rest."""

    __slots__ = ("mw", "lam_min")

    mw: float
    lam_min: float


class CompiledChainEvaluator(ChainEvaluator):
    """The closed-chain model at one configuration, compiled: J, G, M, m^w, m^s, exact gradient."""

    def __init__(self, chain: ChainModel, momentum: MomentumModel, rate_limit: np.ndarray):
        super().__init__(chain, momentum, rate_limit)
        self.warm_up()

    def warm_up(self) -> None:
        """Compile, or load from numba's cache, every kernel with the argument types of a run, so
        that no compile lands inside a timed closed loop (about 1 s per process from the cache)."""
        th = np.full(self.n, 0.1)
        st = self.state(np.zeros(3), np.eye(3), th)
        self.manipulability(st)
        for index in ("mw", "ms"):
            chain_gradient(*self._gradient_args(st), index == "ms", np.eye(6)[0])
        self.task_errors(st, st.target_p, st.target_R, np.zeros(6), 1.0)

    def _gradient_args(self, st: ChainState) -> tuple:
        L = st.L if st.L is not None else np.eye(6 * self.N)  # (a numpy-path state: never solved with)
        return (
            st.J, st.Y, st.Z, L, st.M, st.T6, st.ee_p, st.r, st.Xi, st.H, st.K, st.S, st.LI, st.Js,
            self._w2, self._chi, self._arm_of,
        )  # fmt: skip

    def state(self, base_p: np.ndarray, base_R: np.ndarray, theta: np.ndarray) -> ChainState:
        """Kinematics, composite inertias, J, G^T and the manipulability factors (JJt, L, Z, Y, M)."""
        bp = np.ascontiguousarray(base_p, dtype=float)
        bR = np.ascontiguousarray(base_R, dtype=float)
        th = np.ascontiguousarray(theta, dtype=float)
        X, S, Xi, H, LI, K, Js, T6, J, r, GT, JJt, L, Z, Y, M, mw, lam_min, ok = chain_state(
            bp, bR, th, self._Kmat, self._jslot, self._offset, self._body_slot, self._E, self._DL,
            self._link_slot, self._chi, self._grasp_p, self.w_diag, self.ns,
        )  # fmt: skip
        if not ok:  # a degenerate state: the numpy path's own handling
            return super().state(base_p, base_R, theta)
        N, ns = self.N, self.ns
        st = CompiledChainState()
        st.mw, st.lam_min = mw, lam_min
        st.base_p, st.base_R = base_p, base_R
        st.frames = X
        Te, Tt = X[:, ns - 2], X[0, ns - 1]
        st.ee_p, st.ee_R = Te[:, :3, 3], Te[:, :3, :3]
        st.target_p, st.target_R = Tt[:3, 3], Tt[:3, :3]
        st.S, st.Xi, st.H, st.LI, st.K, st.Js, st.r = S, Xi, H, LI, K, Js, r
        st.T6, st.Te = T6, T6[:N]
        st.J, st.GT = J, GT
        st.JJt, st.L, st.Z, st.Y, st.M = JJt, L, Z, Y, M
        return st

    def gradient(
        self, st: ChainState, index: str = "mw", u: np.ndarray | None = None
    ) -> tuple[float, np.ndarray, np.ndarray]:
        """(m, dm/dx_b (6,), dm/dtheta (n,)), exact; x_b = [r_b; w_b] with w_b an inertial rotation."""
        self.manipulability(st)  # (filled already on a compiled state)
        if st.L is None:  # J J^T singular: the numpy path solves it its own way
            return super().gradient(st, index, u)
        if index == "ms":
            assert u is not None, "m^s needs a direction u"
            uu = np.ascontiguousarray(u, dtype=float)
        else:
            uu = np.zeros(6)
        m, g_xb, g_th, ok = chain_gradient(*self._gradient_args(st), index == "ms", uu)
        if not ok:
            return super().gradient(st, index, u)
        return m, g_xb, g_th

    def index_w_of(self, st: ChainState) -> float:
        """m^w = det(M)^-1/2 at the state."""
        if isinstance(st, CompiledChainState) and st.mw > 0.0:
            return st.mw
        return self.index_w(self.manipulability(st))

    def sigma_min_sq_of(self, st: ChainState) -> float:
        """Smallest eigenvalue of the state's J J^T, clipped at 0."""
        if isinstance(st, CompiledChainState):
            return max(float(st.lam_min), 0.0)
        return self.sigma_min_sq(st.JJt)

    def task_errors(
        self, st: ChainState, ref_p: npt.ArrayLike, R_goal: np.ndarray, twist: np.ndarray, gain: float
    ) -> tuple[np.ndarray, np.ndarray]:
        """(e, rhs): the end-effector pose error towards the goal pose (ref_p [m], R_goal) (6N,) and
        G^T twist + gain e, G at the goal attitude (TaskModel.terms' numpy lines, compiled)."""
        return pose_terms(
            st.ee_p, st.ee_R, np.asarray(ref_p, dtype=float), np.ascontiguousarray(R_goal, dtype=float),
            twist, self._grasp_p, self._grasp_R, gain,
        )  # fmt: skip
