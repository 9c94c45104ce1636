"""The joint-rate limit (Eq. 22c): -thetadot_max <= thetadot <= thetadot_max, as bounds."""

from __future__ import annotations

from typing import TYPE_CHECKING

from .base import THETADOT, Piece, register

if TYPE_CHECKING:
    from ..problem import QPProblem
    from ..task import TaskTerms

__all__ = ["JointRateLimit"]


@register
class JointRateLimit(Piece):
    name = "rate_limit"

    def contribute(self, terms: TaskTerms, qp: QPProblem) -> None:
        limit = self.task.rate_limit  # (n,) [rad/s]
        qp.bound(THETADOT, -limit, limit)
