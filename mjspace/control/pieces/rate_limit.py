"""The joint-rate limit (Eq. 22c): -thetadot_max <= thetadot <= thetadot_max, as bounds."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from .base import THETADOT, Piece, register

if TYPE_CHECKING:
    from ..problem import QPProblem
    from ..task import TaskModel, TaskTerms

__all__ = ["JointRateLimit", "LIMIT_RTOL", "beyond_limit"]

# A commanded rate is beyond the limit when |thetadot| > limit (1 + LIMIT_RTOL): the bound
# itself, with room for the solvers' round-off on it. The one tolerance every count of
# commands beyond the limit uses (summary, experiments, report).
LIMIT_RTOL = 1e-9


def beyond_limit(rates: np.ndarray, limit: float | np.ndarray) -> np.ndarray:
    """Elementwise |rates| > limit (1 + LIMIT_RTOL): which rates [rad/s] exceed the limit [rad/s]."""
    return np.abs(rates) > np.asarray(limit) * (1 + LIMIT_RTOL)


@register
class JointRateLimit(Piece):
    name = "rate_limit"

    def __init__(self, task: TaskModel):
        super().__init__(task)
        self._lower: tuple[np.ndarray, np.ndarray] | None = None  # (rate_limit, -rate_limit)

    def contribute(self, terms: TaskTerms, qp: QPProblem) -> None:
        limit = self.task.rate_limit  # (n,) [rad/s]
        if self._lower is None or self._lower[0] is not limit:  # -limit made once for the task's limit
            self._lower = (limit, -limit)
        qp.bound(THETADOT, self._lower[1], limit)
