"""The closed-chain task (Eq. 22b) as hard equality rows, and its relaxed variant.

Rows. For a grasp matrix G and U_n (6N x 6N-6) an orthonormal basis of the end-effector
twists no target twist explains (internal motions), T = [(G G^T)^-1 G; U_n^T] is invertible,
so the closed-chain equality J thetadot = rhs (rhs = G^T xdot_t^d + Lambda e, G at the goal
attitude) is the same as M thetadot = c with M = T J, c = T rhs, for any such G: six
target-twist rows (the twist the end-effector motion gives the target) over 6N - 6 internal
rows. Position-only tracking (``free_rotation``) keeps the three linear target rows only: the
target's rotation is free. In these rows every weight of the problem is of order 1 (well
scaled for ADMM).

- ``closed_chain``: M thetadot = c, no slack: the paper's Eq. 22 exactly, in the rows of G at
  the goal attitude (terms.G; any invertible T gives the same solution set).
- its :meth:`~ClosedChainTask.relaxed` variant, for states where the rate limits cannot meet
  the equality, in the rows of G_meas, the grasp matrix at the MEASURED target attitude
  (terms.G_meas): M_t thetadot - s = c_t, M_n thetadot = c_n - delta, cost 1/2 |s|^2, so that
  J thetadot = rhs + G_meas^T s - U_n delta. The target's twist misses the commanded one by s
  (least squares: the achievable target twist nearest to the commanded feed-forward plus
  feedback twist), and the internal motion is U_n^T J thetadot = U_n^T Lambda e_c, the feedback
  on the closed chain's own error e_c (each end effector against the measured target's grasp,
  ~1e-7 m in the welded plant) and nothing else: a welded grasp's end-effector twists lie in
  range(G_meas^T), so the command never asks the plant to stretch its welds. delta = U_n^T (rhs -
  Lambda e_c) is what Eq. 22's rhs asks beyond that: the pose feedback is linear in each end
  effector's error, and when the target lags its goal attitude by phi the grasp points must move
  along arcs, not the chords e measures (internal, ~ |phi|^2 |r_i| / 2 times Lambda), and the
  feed-forward G^T xdot_t^d, at the goal attitude, holds w_d x (r_goal - r_meas). Both pieces'
  rows were once G's at the goal attitude, and the relaxed commands asked for an internal motion
  (measured on circle_base_attitude: |U_n^T J thetadot| at the measured grasp 3.6e-3 median, up
  to 2.7e-2, in m/s and rad/s, nearly all of it delta; now 2.3e-7, up to 6.3e-6, the closure
  feedback) that the welded plant cannot make: its servos fought the welds. delta enters as
  its column times a variable held at 1 (the miss block's last column), so that with the miss
  block at zero the relaxed constraints are Eq. 22's (T_meas is invertible): the relaxed
  problem's multipliers still prove Eq. 22 infeasible (control/farkas.py, which fixes the block
  at zero). With the target's rotation free the goal attitude is the
  measured one: G_meas is G, delta is 0 to round-off, and the relaxed rows are Eq. 22's plus s,
  without the column.

For the closed-form solver the equality is met exactly (damped near singularities).
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from .base import THETADOT, Piece, register

if TYPE_CHECKING:
    from ..problem import QPProblem
    from ..task import MeasuredGrasp, TaskModel, TaskTerms

__all__ = ["ClosedChainTask", "RelaxedClosedChain", "ClosedChainRows", "TurnedRows", "internal_basis", "MISS"]

# The relaxed variant's variable block: the target twist's miss s (nt,) [m/s, rad/s], then (full pose only)
# the variable held at 1 that carries delta (module docstring). Fixed at zero, the block leaves Eq. 22.
MISS = "s"


def internal_basis(G: np.ndarray) -> np.ndarray:
    """Orthonormal basis (6N, 6N - 6) of the end-effector twists orthogonal to range(G^T)."""
    Q, _ = np.linalg.qr(G.T, mode="complete")
    return Q[:, G.shape[0] :]


class ClosedChainRows:
    """T (rows x 6N) for one grasp matrix G: target-twist rows (six, or the three linear) over internal rows."""

    def __init__(self, G: np.ndarray, free_rotation: bool):
        self.U_n = internal_basis(G)  # (6N, 6N - 6) internal end-effector motions
        self.G_left = np.linalg.solve(G @ G.T, G)  # (6, 6N): end-effector twists -> the target twist they imply
        self.nt = 3 if free_rotation else 6
        self.T = np.vstack([self.G_left[: self.nt], self.U_n.T])
        self.G, self.free_rotation = G, free_rotation
        self._internal_blocks: np.ndarray | None = None
        self._target_blocks: np.ndarray | None = None
        self._all_blocks: np.ndarray | None = None

    def turned(self, grasp: MeasuredGrasp, with_T: bool = False) -> TurnedRows:
        """These rows for the same grasp turned by the target attitude grasp.R (3, 3) (TurnedRows); with_T: T
        made at once too (the relaxed problem's rows), from the same batched product as G_left."""
        return TurnedRows(self, grasp, with_T)

    @property
    def target_blocks(self) -> np.ndarray:
        """G_left (6, 2N, 3) by three-vectors: what TurnedRows turns (a view, made once)."""
        if self._target_blocks is None:
            self._target_blocks = self.G_left.reshape(6, self.G_left.shape[1] // 3, 3)
        return self._target_blocks

    @property
    def all_blocks(self) -> np.ndarray:
        """target_blocks over internal_blocks (12N - 6, 2N, 3) (made once), turned by one batched product: numpy
        makes one BLAS call per 2N x 3 block either way, so each block's product is the same bit for bit."""
        if self._all_blocks is None:
            self._all_blocks = np.concatenate([self.target_blocks, self.internal_blocks])
        return self._all_blocks

    @property
    def internal_blocks(self) -> np.ndarray:
        """U_n^T (6N - 6, 2N, 3) by three-vectors: what TurnedRows turns (made once: the same C-ordered array the
        reshape makes from U_n^T each time)."""
        if self._internal_blocks is None:
            m, n6 = self.U_n.shape[1], self.U_n.shape[0]
            self._internal_blocks = self.U_n.T.reshape(m, n6 // 3, 3)
        return self._internal_blocks

    def target_slack(self, residual: np.ndarray) -> np.ndarray:
        """s (6,) with residual = G^T s + U_n s_n, residual = J thetadot - rhs (angular part 0 when free)."""
        s = self.G_left @ residual
        if self.free_rotation:
            s[3:] = 0.0
        return s

    def miss(self, residual: np.ndarray) -> float:
        """|J thetadot - rhs| with the free target rotation's share taken out (the equality's own norm)."""
        if self.free_rotation:
            residual = residual - self.G[3:].T @ (self.G_left[3:] @ residual)
        return math.sqrt(float(residual @ residual))


class TurnedRows(ClosedChainRows):
    """ClosedChainRows of a grasp turned by the target attitude R from the rows `upright` made at R = I.

    A grasp's offsets turn with the target, r_i = R r_i^0 and [R r]x = R [r]x R^T, so G = D G_0 D_N^T
    (D = diag(R, R), D_N = diag(R, ..., R) over the 2N three-vectors): then G_left = D G_left_0 D_N^T
    exactly, and D_N U_n^0 is an orthonormal basis of the same internal motions. This replaces a QR and a
    solve per step by a few 3 x 3 products (measured 37-56 us -> 9-14 us at a load average of 3;
    tests/control/test_closed_chain_rows.py checks them against the direct rows). G_left is made at once;
    T and U_n (the relaxed problem's rows) and G when first read: a step that solved Eq. 22 reads G_left
    only (the command's target slack)."""

    def __init__(self, upright: ClosedChainRows, grasp: MeasuredGrasp, with_T: bool = False):
        self.nt, self.free_rotation, self.grasp = upright.nt, upright.free_rotation, grasp
        self._upright = upright
        self._T: np.ndarray | None = None  # T and U_n, when first read (or at once, with_T)
        self._U_n: np.ndarray | None = None
        self._internal_blocks = self._target_blocks = self._all_blocks = None  # (for turning these rows in turn)
        R, n6 = grasp.R, upright.G.shape[1]
        if with_T:  # every block turned in one product: G_left's six, then T's internal rows
            turned = upright.all_blocks @ R.T
            G_left = turned[:6].reshape(2, 3, n6)
        else:
            G_left = (upright.target_blocks @ R.T).reshape(2, 3, n6)  # G_left_0 D_N^T, by 3-row blocks
        self.G_left = (R @ G_left).reshape(6, n6)  # D (G_left_0 D_N^T)
        if with_T:
            self._T = self._assemble_T(turned[6:])

    def _assemble_T(self, internal: np.ndarray) -> np.ndarray:
        """T from the turned internal blocks (6N - 6, 2N, 3) and G_left's first nt rows (its target rows)."""
        m, n6 = internal.shape[0], self._upright.G.shape[1]
        T = np.empty((self.nt + m, n6))
        T[self.nt :] = internal.reshape(m, n6)  # (D_N U_n^0)^T = U_n^0T D_N^T
        T[: self.nt] = self.G_left[: self.nt]
        return T

    # (plain properties: functools.cached_property takes a lock on every read in Python 3.11)
    @property
    def T(self) -> np.ndarray:  # type: ignore[override]
        if self._T is None:
            self._T = self._assemble_T(self._upright.internal_blocks @ self.grasp.R.T)
        return self._T

    @property
    def U_n(self) -> np.ndarray:  # type: ignore[override]
        if self._U_n is None:
            self._U_n = self.T[self.nt :].T
        return self._U_n

    @property
    def G(self) -> np.ndarray:  # type: ignore[override]
        return self.grasp.G


@register
class ClosedChainTask(Piece):
    name = "closed_chain"
    is_task = True

    def __init__(self, task: TaskModel):
        super().__init__(task)
        N = task.eval.N
        self.free_rotation = task.free_rotation  # fixed for the run, like the row count
        self.nt = 3 if self.free_rotation else 6  # target-twist rows
        self.m = self.nt + 6 * N - 6  # equality rows
        self._rows: ClosedChainRows | None = None  # at the goal attitude (Eq. 22)
        self._measured: TurnedRows | None = None  # at the measured attitude (the relaxed problem)
        self._upright: ClosedChainRows | None = None  # at the identity attitude: turned into the measured rows

    def rows(self) -> tuple[int, int]:
        return self.m, 0

    def closed_chain_rows(self, terms: TaskTerms) -> ClosedChainRows:
        """Eq. 22's T, of the goal attitude's grasp matrix: remade only when the goal attitude changes (the
        free rotation is the task model's, as terms.free_rotation)."""
        r, G = self._rows, terms.G
        if r is None or not (G is r.G or np.array_equal(G, r.G)):
            r = self._rows = ClosedChainRows(G, self.free_rotation)
        return r

    def measured_rows(self, terms: TaskTerms, with_T: bool = False) -> ClosedChainRows:
        """The relaxed problem's T, of the measured attitude's grasp matrix (Eq. 22's rows when the target's
        rotation is free: the goal attitude is then the measured one, the same G). with_T: where the rows are
        remade, T is made at once with G_left (TurnedRows), for the relaxed problem that reads it."""
        grasp, r = terms.measured, self._measured
        if grasp is None:
            return self.closed_chain_rows(terms)
        # remade where G_meas changes (MeasuredGrasp.same_grasp: its points' elementwise test, G itself not made)
        if r is None or not grasp.same_grasp(r.grasp):
            if self._upright is None:  # the rows at the identity attitude, turned to the measured one each step
                self._upright = ClosedChainRows(self.task.eval.grasp_transpose(np.eye(3)).T, self.free_rotation)
            r = self._measured = self._upright.turned(grasp, with_T)
        return r

    def contribute(self, terms: TaskTerms, qp: QPProblem) -> None:
        T = self.closed_chain_rows(terms).T
        rows = qp.layout.eq[self.name]
        # products written in place (BLAS's own call either way: the rows have unit stride)
        np.matmul(T, terms.J, out=qp.A_eq[rows, qp.layout.var[THETADOT]])
        np.matmul(T, terms.rhs, out=qp.b_eq[rows])

    def relaxed(self) -> RelaxedClosedChain:
        return RelaxedClosedChain(self)

    def residual(self, terms: TaskTerms, thetadot: np.ndarray) -> tuple[np.ndarray, float]:
        """(target-twist miss s (6,) with J thetadot - rhs = G_meas^T s + U_n s_n, equality miss |J thetadot -
        rhs| outside a free rotation) of a command."""
        r = self.measured_rows(terms)
        res = terms.J @ thetadot - terms.rhs
        return r.target_slack(res), r.miss(res)


class RelaxedClosedChain(Piece):
    """The task's rows at the measured grasp with the target twist's miss s as variables: M_t thetadot - s = c_t,
    M_n thetadot = c_n - delta, cost 1/2 |s|^2 (module docstring). delta enters as its column times a variable
    held at 1 (the block's last column, full-pose tracking only), so that with the block at zero the constraints
    are Eq. 22's. Shares the rows (and their cache) of the exact piece it relaxes."""

    name = "closed_chain"

    def __init__(self, exact: ClosedChainTask):
        super().__init__(exact.task)
        self.exact = exact
        # With the rotation free the goal attitude is the measured one: delta is 0 (to round-off), no column.
        self.holds_delta = not exact.free_rotation
        nt, k = exact.nt, exact.nt + int(self.holds_delta)
        # the miss block's constant entries (written once into the builder's empty problem, constant()): -I against
        # the target rows, unit costs, the held variable at 1
        self._minus_eye, self._ones = -np.eye(nt), np.ones(k)
        lo, hi = np.full(k, -np.inf), np.full(k, np.inf)
        lo[nt:] = hi[nt:] = 1.0
        self._held = (lo, hi)

    def variables(self) -> dict[str, int]:
        return {MISS: self.exact.nt + int(self.holds_delta)}

    def rows(self) -> tuple[int, int]:
        return self.exact.rows()

    def contribute(self, terms: TaskTerms, qp: QPProblem) -> None:
        r = self.exact.measured_rows(terms, with_T=True)
        rows, var, nt = qp.layout.eq[self.name], qp.layout.var, self.exact.nt
        T = r.T
        np.matmul(T, terms.J, out=qp.A_eq[rows, var[THETADOT]])  # (in place, as in ClosedChainTask.contribute)
        np.matmul(T, terms.rhs, out=qp.b_eq[rows])
        if self.holds_delta:
            s = var[MISS]
            qp.A_eq[rows.start + nt : rows.stop, s.stop - 1] = self.forbidden_internal(terms, r)

    def constant(self, qp: QPProblem) -> None:
        """The miss block's entries no state changes: -I against the target rows, the unit costs, the held
        variable at 1 (the same writes contribute() made each step, into entries no other piece writes)."""
        rows, s, nt = qp.layout.eq[self.name], qp.layout.var[MISS], self.exact.nt
        qp.A_eq[rows.start : rows.start + nt, s.start : s.start + nt] = self._minus_eye
        qp.add_cost(MISS, P_diag=self._ones)  # (the held variable's share is a constant)
        if self.holds_delta:
            qp.bound(MISS, *self._held)

    def forbidden_internal(self, terms: TaskTerms, r: ClosedChainRows) -> np.ndarray:
        """delta = U_n^T (rhs - Lambda e_c) (6N - 6,) [m/s, rad/s], U_n at the measured grasp: the internal
        motion Eq. 22 asks beyond the closure feedback Lambda e_c (TaskModel.closure_error), which no rigid
        motion of the grasp gives (module docstring: the chords of the pose error, the goal attitude's
        feed-forward)."""
        e_c = self.task.closure_error(terms)
        return r.U_n.T @ (terms.rhs - self.task.gain * e_c)

    def relaxed(self) -> RelaxedClosedChain:
        return self
