"""ChainEvaluator with its per-step arithmetic compiled (numba, :mod:`.compiled_kernels`).

The same constants, the same ChainState, the same public methods; only :meth:`state`
(kinematics, composite inertias, J, G^T, and M with its factors, all in one compiled call),
:meth:`terms_state` and :meth:`gradient` run compiled. The state's arrays come back in one
buffer (:mod:`.compiled_packing`), each made a view when it is first read. Where a
factorisation fails (a singular J J^T, an indefinite M for m^w) the numpy path of
:class:`~.evaluator.ChainEvaluator` answers, so the two never differ in how they treat
degenerate states. Agreement with the numpy path
and with the batched reference model: tests/model/test_compiled_evaluator.py.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import numpy.typing as npt
from numba import njit

from . import compiled_kernels as ck
from . import compiled_packing as cp
from . import compiled_warmup
from .compiled_packing import Packing
from .compiled_pages import release_llvm_pages
from .compiled_terms import rotation_vector
from .evaluator import ChainEvaluator, ChainState
from .kinematics import ChainModel
from .momentum import MomentumModel

__all__ = ["CompiledChainEvaluator", "CompiledChainState"]

# numba's Dispatcher is typed as taking no arguments; the kernels' own signatures are in compiled_kernels
chain_state_packed: Any = cp.chain_state_packed
chain_terms_packed: Any = cp.chain_terms_packed
chain_gradient: Any = ck.chain_gradient
chain_maps_kernel: Any = ck.chain_maps

# Views of the frames (and of T6) that ChainState names too: name -> (the array, its index for (N, ns))
_DERIVED = {
    "ee_p": ("frames", lambda N, ns: (slice(None), ns - 2, slice(None, 3), 3)),
    "ee_R": ("frames", lambda N, ns: (slice(None), ns - 2, slice(None, 3), slice(None, 3))),
    "target_p": ("frames", lambda N, ns: (0, ns - 1, slice(None, 3), 3)),
    "target_R": ("frames", lambda N, ns: (0, ns - 1, slice(None, 3), slice(None, 3))),
    "Te": ("T6", lambda N, ns: slice(None, N)),
}


@njit(cache=True, error_model="numpy")
def rotation_vectors_into(R: np.ndarray, out: np.ndarray) -> None:  # pragma: no cover - compiled
    """out[i, 3:] = evaluator._rotation_vector_rows's row i for the rotations R (N, 3, 3), out (N, 6), by
    compiled_terms' rotation vector (the same scalar operations in the same order: Python's float arithmetic
    is IEEE double, as numba's without fastmath), without the lists around them (measured: 6.0 -> 1.3 us for
    N = 2). Bit for bit: tests/model/test_compiled_pose_error.py."""
    for n in range(R.shape[0]):
        out[n, 3], out[n, 4], out[n, 5] = rotation_vector(R[n])


class CompiledChainState(ChainState):
    """ChainState with m^w and the smallest eigenvalue of J J^T, computed with the rest.

    Its arrays are views of the kernel's one buffer (compiled_packing), each made when it is first
    read and kept in its slot from then on (__getattr__ is only called for a slot not yet filled)."""

    __slots__ = ("mw", "lam_min", "_buf", "_packing")

    mw: float
    lam_min: float

    def __init__(
        self, buf: np.ndarray, packing: Packing, base_p: np.ndarray, base_R: np.ndarray, mw: float, lam: float
    ):
        self._buf, self._packing = buf, packing
        self.base_p, self.base_R = base_p, base_R
        self.mw, self.lam_min = mw, lam
        self.Jm = None  # the numpy path's, on demand (ChainEvaluator.joint_jacobian)

    def __getattr__(self, name: str) -> Any:
        if name in _DERIVED:
            base, index = _DERIVED[name]
            value = getattr(self, base)[index(self._packing.N, self._packing.ns)]
        elif not name.startswith("_") and name in self._packing.fields:
            value = self._packing.view(self._buf, name)
        else:
            raise AttributeError(f"{type(self).__name__!r} object has no attribute {name!r}")
        setattr(self, name, value)
        return value


class CompiledChainEvaluator(ChainEvaluator):
    """The closed-chain model at one configuration, compiled: J, G, M, m^w, m^s, exact gradient."""

    def __init__(self, chain: ChainModel, momentum: MomentumModel, rate_limit: np.ndarray, warm: bool = True):
        """warm: compile, or load, every kernel now (warm_up); False leaves it to the first calls."""
        super().__init__(chain, momentum, rate_limit)
        self.packing = Packing(self.N, self.n, self.ns)
        f = self.packing.fields  # where terms_state reads what every step reads: (entries, shape), or entries
        self._read = (f["J"], f["M"], f["frames"], f["e"][0], f["rhs"][0], f["Hb"], f["Hm"], f["grad"][0])
        self._consts = (
            self._Kmat, self._jslot, self._offset, self._body_slot, self._E, self._DL, self._link_slot,
            self._chi, self._grasp_p,
        )  # fmt: skip
        if warm:
            self.warm_up()

    def warm_up(self) -> None:
        """Compile, or load from numba's cache, every kernel with the argument types of a run, so
        that no compile or cache load lands inside a timed closed loop (about 1 s per process from
        the cache); then LLVM's pages are released (``compiled_pages``: about 60-85 MB resident).
        Where no warm-up has finished here yet, the terms kernel compiles meanwhile in a helper
        process (``compiled_warmup``)."""
        helper = compiled_warmup.start_helper()
        th = np.full(self.n, 0.1)
        st = self.state(np.zeros(3), np.eye(3), th)
        self.manipulability(st)
        for index in ("mw", "ms"):
            chain_gradient(*self._gradient_args(st), index == "ms", np.eye(6)[0])
        self.pose_error(st, st.ee_p, st.ee_R)
        compiled_warmup.join_helper(helper)
        self.warm_terms()
        release_llvm_pages()
        compiled_warmup.mark_warm()

    def warm_terms(self) -> None:
        """Compile, or load, the terms kernel (chain_terms_packed) with a run's argument types; its
        inputs made contiguous by terms_state, their values do not matter (the numpy path's state)."""
        th = np.full(self.n, 0.1)
        st = ChainEvaluator.state(self, np.zeros(3), np.eye(3), th)
        self.terms_state(
            np.zeros(3), np.eye(3), th, st.target_p, st.target_R, False, np.zeros(6), 1.0, np.eye(6)[0], "ms", True
        )

    def _gradient_args(self, st: ChainState) -> tuple:
        L = st.L if st.L is not None else np.eye(6 * self.N)  # (a numpy-path state: never solved with)
        return (
            st.J, st.Y, st.Z, L, st.M, st.T6, st.ee_p, st.r, st.Xi, st.H, st.K, st.S, st.LI, st.Js,
            self._w2, self._chi, self._arm_of,
        )  # fmt: skip

    def consts(self) -> tuple:
        """The constant maps the kernels take (compiled_kernels.chain_state)."""
        return self._consts

    def state(self, base_p: np.ndarray, base_R: np.ndarray, theta: np.ndarray) -> ChainState:
        """Kinematics, composite inertias, J, G^T and the manipulability factors (JJt, L, Z, Y, M)."""
        bp = np.ascontiguousarray(base_p, dtype=float)
        bR = np.ascontiguousarray(base_R, dtype=float)
        th = np.ascontiguousarray(theta, dtype=float)
        buf, mw, lam, ok = chain_state_packed(bp, bR, th, self._consts, self.w_diag, self.ns)
        if not ok:  # a degenerate state: the numpy path's own handling
            return super().state(base_p, base_R, theta)
        return CompiledChainState(buf, self.packing, base_p, base_R, mw, lam)

    def maps(
        self, base_p: np.ndarray, base_R: np.ndarray, theta: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray] | None:
        """(frames, Xi, H, K, S_tot): the frames (B, N, ns, 4, 4), joint twists (B, n, 6), composite
        terms (B, n, 6), K = S_tot^-1 H^T (B, 6, n) and system inertia (B, 6, 6) at the joint vectors
        theta (B, n) [rad], the base at (base_p [m], base_R): bit for bit state(base_p, base_R,
        theta[i]).frames, .Xi, .H, .K and .S[-1], without the rest of the state, in one call; None
        where a factorisation failed."""
        bp = np.ascontiguousarray(base_p, dtype=float)
        bR = np.ascontiguousarray(base_R, dtype=float)
        th = np.ascontiguousarray(theta, dtype=float)
        X, Xi, H, K, S_tot, ok = chain_maps_kernel(bp, bR, th, self._consts, self.ns)
        return (X, Xi, H, K, S_tot) if ok else None

    def base_maps(self, theta: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
        """K = S_tot^-1 H^T (B, 6, n) and S_tot (B, 6, 6) at the joint vectors theta (B, n), the base at
        the origin of its own frame: with zero momentum the base twist there is -K u (Eq. 4) and
        S_tot holds the centre of mass. Bit for bit state(0, I, theta[i]).K and .S[-1], without the
        rest of the state (the kinematic plant's model pass); None where a factorisation failed."""
        out = self.maps(np.zeros(3), np.eye(3), theta)
        return None if out is None else (out[3], out[4])

    def kinematic_state(self, base_p: np.ndarray, base_R: np.ndarray, theta: np.ndarray) -> ChainState:
        """A ChainState with only its pose, frames (ee_p, ee_R, target_p, target_R), Xi, H and K, bit
        for bit state()'s (from maps: no Jacobians, no manipulability; measured: 31 -> 18 us); the
        full state where a factorisation fails."""
        out = self.maps(base_p, base_R, np.asarray(theta, dtype=float)[None])
        if out is None:
            return self.state(base_p, base_R, theta)
        st = ChainState()
        st.base_p, st.base_R = base_p, base_R
        st.frames = frames = out[0][0]
        st.ee_p, st.ee_R = frames[:, self.ns - 2, :3, 3], frames[:, self.ns - 2, :3, :3]
        st.target_p, st.target_R = frames[0, self.ns - 1, :3, 3], frames[0, self.ns - 1, :3, :3]
        st.Xi, st.H, st.K = out[1][0], out[2][0], out[3][0]
        return st

    def terms_state(
        self,
        base_p: np.ndarray,
        base_R: np.ndarray,
        theta: np.ndarray,
        ref_p: npt.ArrayLike,
        ref_R: npt.ArrayLike,
        free_rotation: bool,
        twist: np.ndarray,
        gain: float,
        u: np.ndarray,
        index: str,
        need_gradient: bool,
    ) -> tuple[ChainState, np.ndarray, np.ndarray, np.ndarray, float, np.ndarray, np.ndarray, np.ndarray | None]:
        """What TaskModel.terms computes at a state, in one compiled call: (state, R_goal, e, rhs,
        m^s along u, H_bc, H_mc, total rate gradient of `index` or None). R_goal is the reference
        attitude, or the state's own target attitude when `free_rotation`; e the end-effector
        pose error towards T_goal tTe_i; rhs = G^T twist + gain e at R_goal (6N,); H_mc (6, n) = H^T."""
        bp = np.ascontiguousarray(base_p, dtype=float)
        bR = np.ascontiguousarray(base_R, dtype=float)
        th = np.ascontiguousarray(theta, dtype=float)
        R_ref = np.ascontiguousarray(ref_R if not free_rotation else np.eye(3), dtype=float)
        rp = np.ascontiguousarray(ref_p, dtype=float)
        # every array contiguous: a strided one (st.target_p in warm_up) is another signature, a
        # second kernel loaded from the cache (memory, and a load inside the loop's first step)
        buf, mw, lam, ok, ms, ok_grad = chain_terms_packed(
            bp, bR, th, self._consts, self._grasp_R, self.w_diag, self._w2, self._arm_of, self.ns,
            rp, R_ref, free_rotation, twist, gain, u, index == "ms", need_gradient,
        )  # fmt: skip
        if not ok:  # a degenerate state: the numpy path's own handling
            st = ChainEvaluator.state(self, base_p, base_R, theta)
            R_goal = st.target_R if free_rotation else np.asarray(ref_R, dtype=float)
            p_des, R_des = self.desired_ee(ref_p, R_goal)
            e = self.pose_error(st, p_des, R_des)
            rhs = self.grasp_transpose(R_goal) @ twist + gain * e
            ms = self.index_s(self.manipulability(st), u)
            grad = self.rate_gradient(st, index, u)[1] if need_gradient else None
            return st, R_goal, e, rhs, ms, *self.momentum_matrices(st), grad
        st = CompiledChainState(buf, self.packing, base_p, base_R, mw, lam)
        # what every step reads, made here (fewer calls than through __getattr__); the rest on demand
        at_J, at_M, at_frames, at_e, at_rhs, at_Hb, at_Hm, at_grad = self._read
        st.J, st.M = buf[at_J[0]].reshape(at_J[1]), buf[at_M[0]].reshape(at_M[1])
        st.frames = frames = buf[at_frames[0]].reshape(at_frames[1])
        st.target_R = frames[0, self.ns - 1, :3, :3]
        e, rhs, Hb, Hm = buf[at_e], buf[at_rhs], buf[at_Hb[0]].reshape(at_Hb[1]), buf[at_Hm[0]].reshape(at_Hm[1])
        grad = None
        if need_gradient:  # (not ok_grad: M not positive definite for m^w, the numpy path answers)
            grad = buf[at_grad] if ok_grad else self.rate_gradient(st, index, u)[1]
        R_goal = st.target_R.copy() if free_rotation else R_ref  # (contiguous, as the kernel's own copy was)
        return st, R_goal, e, rhs, ms, Hb, Hm, grad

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

    def pose_error(self, st: ChainState, p_des: np.ndarray, R_des: np.ndarray) -> np.ndarray:
        """ChainEvaluator.pose_error, its rotation vectors written by rotation_vectors_into (bit for bit)."""
        e = np.empty((self.N, 6))
        np.subtract(p_des, st.ee_p, out=e[:, :3])
        rotation_vectors_into(R_des @ np.swapaxes(st.ee_R, 1, 2), e)
        return e.reshape(-1)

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
