"""Collision avoidance: a velocity damper on the distance of every checked pair of convex geoms.

For each pair (:mod:`mjspace.control.clearance`: the base, every link, the target and the
scenario's obstacles, less the pairs that touch by construction) with distance d [m] below
the detection distance `collision_detection_distance`, the row

    n . (J_2 - J_1) thetadot  >=  -g (y - d_min) / T  -  n . (u_2 - u_1),   y = d + n . (J_2 - J_1) L

lets the distance the pair is heading for, y, close at most the fraction g = `collision_gain`
of its room above the margin d_min = `collision_margin` per control period T (the form of
mink's CollisionAvoidanceLimit), and asks for that fraction back once y is inside the margin.
L (n,) [rad] is the joints' coast, the angle each lagging servo still turns if its command
dropped to zero (:mod:`.servo_lag`; 0 without servos): y' is the row at the commanded rates
exactly and the plant's d follows y as a weighted mean of its past, so a y kept above the
margin keeps the plant's pair above it. The damper on d alone bounded the commanded rates
only: on circle_clearance the plant's base box and target box, held at the margin with every
command exactly on its row, kept closing at 4-5 mm/s for 0.5 s and ended 7.7 mm inside it.
u_i is a floating obstacle's own velocity at the witness point (zero otherwise): the robot
must make room for what drifts towards it. The rows need not be met at rest (y inside the
margin, a floating obstacle), where the task gives way through the relaxed problem. A pair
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
        y = d if self.task.servo is None else d + A @ self.task.servo.coast()
        lo = np.where(near, -self.k * (y - self.margin) - drift, -np.inf)
        qp.l_in[rows] = lo
