"""A controller solved in closed form: the task's damped pseudoinverse plus null-space terms.

thetadot = J^+ (G^T xdot_t^d + Lambda e) + sum_k term_k((I - J^+ J)), each term from a piece
with a closed form (:meth:`Piece.null_space_term`). Joint-rate limits cannot be imposed this
way: the paper's baselines (pseudoinverse, Whitney 1969; gradient projection, Liegeois 1977)
do not, and the run summary counts the violations.

A piece with joint-rate bounds (:meth:`Piece.rate_bounds`, e.g. ``joint_limits``) is met by
joint clamping (Baerlocher and Boulic 2004): a joint whose rate leaves its bounds is held at
the bound, the task is re-solved with the remaining joints (their damped pseudoinverse, the
null-space terms projected into their null space), until no free joint leaves its bounds;
the task is then met as well as the free joints can.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from ..errors import ConfigError
from .pieces import Piece
from .task import Command, TaskModel, TaskTerms

__all__ = ["ClosedFormController", "equality_miss", "damped_pinv"]


class ClosedFormController:
    """pieces + the pseudoinverse -> a joint-rate command per step."""

    def __init__(self, task: TaskModel, pieces: Sequence[Piece], name: str):
        self.task = task
        self.name = name
        self.pieces = list(pieces)
        names = [p.name for p in self.pieces]
        if not any(getattr(p, "is_task", False) for p in self.pieces):
            raise ConfigError("controller.pieces", f"no task piece in [{', '.join(names)}]", "add 'closed_chain'")
        self.bound_pieces = [p for p in self.pieces if type(p).rate_bounds is not Piece.rate_bounds]
        self.terms_pieces = [p for p in self.pieces if not getattr(p, "is_task", False) and p not in self.bound_pieces]
        for p in self.terms_pieces:
            if type(p).null_space_term is Piece.null_space_term:
                raise ConfigError(
                    "controller.pieces",
                    f"{p.name!r} has no closed form (pieces: {', '.join(names)})",
                    "a QP method (controller.method = 'qp') for limits and objectives",
                )
        self.needs_gradient = any(p.needs_gradient for p in self.pieces)

    def __call__(self, terms: TaskTerms) -> Command:
        thetadot = self._solve(terms)
        if self.bound_pieces:
            thetadot = self._clamped(terms, thetadot)
        return Command(thetadot=thetadot, status="pinv", equality_miss=equality_miss(self.task, terms, thetadot))

    def _solve(self, terms: TaskTerms, free: np.ndarray | None = None, held: np.ndarray | None = None) -> np.ndarray:
        """J^+ rhs plus the null-space terms; with `free` (n,) bool, only those joints move
        (the others at `held` [rad/s]): the task is re-solved for what the held joints leave."""
        if free is None:
            Jp = self.task.pinv(terms)
            thetadot = Jp @ terms.rhs
            if self.terms_pieces:
                null = np.eye(terms.J.shape[1]) - Jp @ terms.J
                for p in self.terms_pieces:
                    thetadot = thetadot + p.null_space_term(terms, null)
            return thetadot
        assert held is not None
        D = free.astype(float)
        Jf = terms.J * D  # the held joints' columns out of the task
        P = self.task.free_rotation_projector(terms) if terms.free_rotation else None
        Jp = damped_pinv(Jf if P is None else P @ Jf, float(self.task.settings.damping_threshold))
        if P is not None:
            Jp = Jp @ P
        thetadot = np.where(free, 0.0, held) + Jp @ (terms.rhs - terms.J @ np.where(free, 0.0, held))
        if self.terms_pieces:
            null = (np.eye(D.size) - Jp @ Jf) * D[:, None] * D[None, :]
            for p in self.terms_pieces:
                thetadot = thetadot + p.null_space_term(terms, null)
        return thetadot

    def _clamped(self, terms: TaskTerms, thetadot: np.ndarray) -> np.ndarray:
        """Joint clamping into every bound piece's rate bounds (module docstring)."""
        n = thetadot.size
        lo, hi = np.full(n, -np.inf), np.full(n, np.inf)
        for p in self.bound_pieces:
            bounds = p.rate_bounds(terms)
            if bounds is not None:
                lo, hi = np.maximum(lo, bounds[0]), np.minimum(hi, bounds[1])
        free = np.ones(n, dtype=bool)
        held = np.zeros(n)
        for _ in range(n):
            out = free & ((thetadot < lo) | (thetadot > hi))
            if not out.any():
                break
            held[out] = np.clip(thetadot[out], lo[out], hi[out])
            free &= ~out
            thetadot = self._solve(terms, free, held)
        return np.clip(thetadot, lo, hi)


def damped_pinv(J: np.ndarray, threshold: float) -> np.ndarray:
    """Right pseudoinverse (n, m) of J, each singular value s below `threshold` damped by
    threshold^2 - s^2 (as TaskModel.pinv damps the smallest); a clamped task may be rank-deficient."""
    U, S, Vt = np.linalg.svd(J, full_matrices=False)
    Sinv = S / np.maximum(S**2, threshold**2) if threshold > 0 else np.where(S > 1e-12 * S[0], 1.0 / S, 0.0)
    return (Vt.T * Sinv) @ U.T


def equality_miss(task: TaskModel, terms: TaskTerms, thetadot: np.ndarray) -> float:
    """|J thetadot - rhs| outside what a free target rotation may absorb."""
    r = terms.J @ thetadot - terms.rhs
    if terms.free_rotation:
        r = task.free_rotation_projector(terms) @ r
    return float(np.linalg.norm(r))
