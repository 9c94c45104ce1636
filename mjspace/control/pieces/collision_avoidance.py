"""Collision avoidance: a velocity damper on the distance of every checked pair of convex geoms.

For each pair (:mod:`mjspace.control.clearance`: the base, every link, the target and the
scenario's obstacles, less the pairs that touch by construction) with distance d [m] below
the detection distance `collision_detection_distance`, the row

    n . (J_2 - J_1) thetadot  >=  -g max(d - d_min, 0) / T  -  n . (u_2 - u_1)

lets the pair close at most the fraction g = `collision_gain` of its room above the margin
d_min = `collision_margin` per control period T, and not at all once within the margin (the
form of mink's CollisionAvoidanceLimit). u_i is a floating obstacle's own velocity at the
witness point (zero otherwise): the robot must make room for what drifts towards it. Without
floating obstacles thetadot = 0 always satisfies the rows, so the QP stays feasible; with one,
the rows need not be met at rest, and the task gives way through the relaxed problem. A pair
beyond the detection distance keeps an empty row with no bound. The rows come from the
controller's own geometry model at the measured state, never the plant's.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from .base import THETADOT, Piece, register

if TYPE_CHECKING:
    from ..problem import QPProblem
    from ..task import TaskModel, TaskTerms

__all__ = ["CollisionAvoidance"]


@register
class CollisionAvoidance(Piece):
    name = "collision_avoidance"

    def __init__(self, task: TaskModel):
        super().__init__(task)
        if task.clearance is None:
            raise ValueError("collision_avoidance needs the controller's geometry model (task.clearance)")
        self.clearance = task.clearance
        s = task.settings
        self.margin = float(s.collision_margin)  # [m]
        self.detect = float(s.collision_detection_distance)  # [m]
        self.k = float(s.collision_gain) / float(s.control_period)  # [1/s]

    def rows(self) -> tuple[int, int]:
        return 0, len(self.clearance.pairs)

    def contribute(self, terms: TaskTerms, qp: QPProblem) -> None:
        st = self.task.last_state
        assert st is not None and terms.theta is not None
        c = self.clearance
        c.set_state(st, terms.theta)
        d, A, drift, _ = c.rows(st, self.detect)
        rows = self.layout.ineq[self.name]
        qp.A_in[rows, self.layout.var[THETADOT]] = A
        near = d < self.detect
        lo = np.where(near, -self.k * np.maximum(d - self.margin, 0.0) - drift, -np.inf)
        qp.l_in[rows] = lo
