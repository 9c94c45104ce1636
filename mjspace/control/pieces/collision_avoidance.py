"""Collision avoidance: a velocity damper on the distance of every checked pair of convex geoms.

For each pair (:mod:`mjspace.control.clearance`: the base, every link, the target and the
scenario's obstacles, less the pairs that touch by construction) with distance d [m] below
the detection distance `collision_detection_distance`, the row

    n . (J_2 - J_1) (thetadot + delta)  >=  -g (min(y, d) - d_min) / T  -  n . (u_2 - u_1)  +  s / T

lets the distance the pair is heading for, y, close at most the fraction g = `collision_gain`
of its room above the margin d_min = `collision_margin` per control period T (the form of
mink's CollisionAvoidanceLimit), and asks for that fraction back once y is inside the margin;
the room is the plant's measured distance d's where that is the smaller (the plant behind its
heading: a floating obstacle coming on, the plant cutting inside its headings' path).
y, the normal n and the Jacobians J_i are taken where the plant is heading: the joints turned by
their coast L (the angle the lagging servos still turn if the command dropped to zero), the base
moved as zero momentum has it (:mod:`.servo_lag`; L = 0 without servos). The joints' heading
moves at thetadot + delta (delta the servo model's drift: velocity products, the inertia
changing), so y' is the row at the commanded rates; linearised at today's state instead, y = d +
A L moves at A c + A' L, which held a heading 0.26 mm inside the margin on circle_clearance. The
damper on d alone let the plant's base box and target box, held at the margin with every command
exactly on its row, close at 4-5 mm/s for 0.5 s and end 7.7 mm inside it.

Offset-free. The row is first order in the command: the distance's curvature along the motion (a
wrist sliding along the base box's face turns towards it) and the servo model's remaining error
make the heading one period on fall short of y + y' T by a persistent e, and a damper that closes
the fraction g of its room a period settles e / g inside the margin: measured on circle_clearance,
e = 10 um a period (of which 0.5 um the servo model's, the rest the curvature), the heading held
0.094 mm and the plant 0.031 mm inside. So each step measures, per pair, how far its heading
distance fell short of what the last step's row predicted for it at the command then issued
(the same witness: reset where it jumped or the pair had no row), s >= 0 (zero where it did
better), and asks for it back: the disturbance estimate of offset-free MPC, one-sided so that it
only makes the row more conservative. The path rows (below) take in the same way the shortfall of
the plant's measured distance against their prediction one period on, times the periods the plant
still moves on the path (j, at most the servos' settling time, ServoLag.settling_time / T): on
circle_drifting_obstacle the plant's one-period prediction for right/link4 - target fell short by
up to 25 um a period, and the plant went 0.05 mm inside the margin without this.

The path. The closed chain's servos have modes from 0.85 ms to 35 ms (every joint alone 10 ms), so
the plant is not a weighted mean of its past headings: measured with the heading rows alone, the
heading held at 19.78 mm while the plant cut 2.4 mm inside it around the base box's edge. So the
servo model predicts where the joints are PATH periods on if this step's command is held one period
and zero after it (theta + free_j + R_j c), and each pair within LOOK_AHEAD of its margin gets, at
each of those states (the floating obstacles drifted there), the row on its distance d_j there,
n . (J_2 - J_1) R_j c >= -g max(d_j - d_min, 0): it closes at most the fraction g of its room, and
where the free path is already inside, it is not made worse (c = 0 always meets these rows). The
POOL rows with the least room are kept.

u_i is a floating obstacle's own velocity at the witness point (zero otherwise): the robot
must make room for what drifts towards it; and its heading is taken against the obstacle where it
is when the plant gets there, y + n . (u_2 - u_1) tau, tau the servos' settling time (the welded
chain's slowest mode's time constant plus the command filter's: ServoLag.settling_time, 62 ms at
the circle's start grasp). The steady lag along the row's K-weighted least motion (22 ms, the tau of
this piece before) left the plant 0.8 mm inside the margin on circle_drifting_obstacle: the QP's motion there runs on
the slow modes, and the plant met its heading's distance against the advancing obstacle 37 ms on
(measured), so the bound taken is the slowest mode's. The rows need not be met at rest (y inside the
margin, a floating obstacle), where the task gives way through the relaxed problem. A pair
beyond the detection distance keeps an empty row with no bound. The rows come from the
controller's own geometry model at the measured state, never the plant's.

Features that jump. mj_geomDistance gives one witness pair; where two features of a pair are
nearly as close (a box turning face to face with another: the target, its attitude free,
against the base's box), the closest point jumps between them (measured 0.8 m apart on
circle_clearance) and the row of one lets the other come in unseen (up to 100 mm/s; with the
lag-aware rows alone that pair ended 6.0 mm inside the margin, 1.6 mm with these rows). So each
pair within LOOK_AHEAD of its margin keeps its witness fixed in its bodies (:class:`Feature`):
the plane through p_1 with normal n on body 1, the point p_2 on body 2. Where the witness jumps
(JUMP), the old feature keeps a second row, on the distance g of its point from its plane, for
MEMORY steps since it was last the closest (g is a lower bound on that point's distance to the
convex geom 1, so the row is never optimistic); and the same pairs are asked again at the state
the plant reaches if it keeps its measured rates for the damper's approach time T / g, so a
feature about to become the closest has its row from now.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from ...model.lie import so3_exp
from .base import THETADOT, Piece, register

if TYPE_CHECKING:
    from ...model.evaluator import ChainState
    from ..problem import QPProblem
    from ..task import TaskModel, TaskTerms

__all__ = ["CollisionAvoidance", "Feature", "JUMP", "MEMORY", "PATH"]

JUMP = 0.02  # [m] a witness point that moved farther than this in its body since the last step jumped
MEMORY = 50  # [control steps] a remembered feature not active again within this many steps is dropped
LOOK_AHEAD = 0.03  # [m] pairs this close to their margin are looked ahead for a new closest feature
PATH = (1, 2, 3, 5, 8, 13)  # [control periods] the times the plant's predicted path is checked at
POOL = 24  # rows for the path, given to the pairs, times and features with the least room


@dataclass(frozen=True)
class Feature:
    """A pair's witness, fixed in its bodies: the plane through p1 with normal n (body 1's frame) and
    the point p2 (body 2's frame), and the step it was last the closest feature."""

    b1: int
    b2: int
    p1: np.ndarray  # (3,) [m] in body 1's frame
    n: np.ndarray  # (3,) unit, body 1's frame
    p2: np.ndarray  # (3,) [m] in body 2's frame
    step: int


@dataclass(frozen=True)
class _Predicted:
    """What one step's rows predicted for the next step's distances, to measure them against: at step
    `step`, per pair i (`features`: its witness, the row's feature), the distance `d[i]` [m] and its
    rate `row[i] @ c + rate[i]` [m/s] at the command c then issued (c held over the period)."""

    step: int
    d: np.ndarray  # (P,) [m]
    row: np.ndarray  # (P, n) [m/rad]
    rate: np.ndarray  # (P,) [m/s]
    features: dict[int, Feature]


@register
class CollisionAvoidance(Piece):
    name = "collision_avoidance"
    reads_servo_model = True

    def __init__(self, task: TaskModel):
        super().__init__(task)
        if task.clearance is None:
            raise ValueError("collision_avoidance needs the controller's geometry model (task.clearance)")
        self.clearance = task.clearance
        s = task.settings
        self.margin = float(s.collision_margin)  # [m]
        self.detect = float(s.collision_detection_distance)  # [m]
        self.k = float(s.collision_gain) / float(s.control_period)  # [1/s]
        self.period = float(s.control_period)  # [s]
        self._active: dict[int, Feature] = {}  # pair index -> its witness at the last step
        self._before: dict[int, Feature] = {}  # pair index -> the feature closest before its witness jumped
        self._path: list[tuple[float, np.ndarray, float]] = []  # the path rows (_path_rows): room, row, extra
        self._heading: tuple[np.ndarray, np.ndarray, np.ndarray] = (np.zeros(0), np.zeros((0, 0)), np.zeros(0))
        self._heading_features: dict[int, Feature] = {}  # pair index -> its witness at the heading
        self._bound = np.zeros(0)  # (P,) [m/s] this step's heading rows' bounds (-inf: no row)
        self._heading_sent: _Predicted | None = None  # the last step's heading rows (_heading_bounds)
        self._path_sent: _Predicted | None = None  # the last step's path rows one period on (_path_rows)
        self._step, self._key = -1, b""

    def rows(self) -> tuple[int, int]:
        # each pair's witness and its remembered feature, then the POOL rows of the path
        return 0, 2 * len(self.clearance.pairs) + POOL

    def contribute(self, terms: TaskTerms, qp: QPProblem) -> None:
        st = self.task.last_state
        assert st is not None and terms.theta is not None
        c = self.clearance
        c.set_state(st, terms.theta)
        d, A, drift, w = c.rows(st, self.detect)
        key = terms.theta.tobytes() + st.base_p.tobytes()
        new_step = key != self._key  # (both problems of one step see the same state)
        if new_step:
            self._key, self._step = key, self._step + 1
            # the witnesses at the measured state, for the features kept in their bodies and the path's shortfall
            measured = self._features(d, w, max(self.detect, self.margin + LOOK_AHEAD))
            self._remember(d, measured)
            self._look_ahead(terms, st, d)
            self._path = self._path_rows(terms, st, d, self._shortfall(self._path_sent, d, measured))
            self._heading = self._heading_rows(terms, st, (d, A, drift, w))
        servo = self.task.servo
        coast = servo.coast(st, terms.theta) if servo is not None else np.zeros(A.shape[1])
        drift = servo.drift(st, terms.theta) if servo is not None else np.zeros(A.shape[1])  # the heading's own
        if new_step:
            self._bound = self._heading_bounds(terms, st, d, drift)
        P = len(c.pairs)
        rows = self.layout.ineq[self.name]
        now, before = slice(rows.start, rows.start + P), slice(rows.start + P, rows.start + 2 * P)
        path = slice(rows.start + 2 * P, rows.stop)
        cols = self.layout.var[THETADOT]
        near = d < self.detect
        qp.A_in[now, cols] = self._heading[1]
        qp.l_in[now] = self._bound
        qp.A_in[before, cols] = 0.0
        qp.l_in[before] = -np.inf
        for i, f in self._before.items():
            if near[i]:
                g, row, u = self._plane_row(st, f)
                qp.A_in[before.start + i, cols] = row
                qp.l_in[before.start + i] = -self.k * (g + row @ coast - self.margin) - u - row @ drift
        qp.A_in[path, cols] = 0.0
        qp.l_in[path] = -np.inf
        for slot, (dp, row, extra) in enumerate(self._path):
            qp.A_in[path.start + slot, cols] = row
            qp.l_in[path.start + slot] = -self.k * max(dp - self.margin, 0.0) + extra

    def _heading_rows(
        self, terms: TaskTerms, st: ChainState, now: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Every pair's distance, row and drift (Clearance.rows) where the plant is heading: the joints
        turned by their coast L, the base moved as zero momentum has it. That distance moves at the
        row times the command exactly (its joints' heading moves at c); the distance d + A L
        linearised at today's state moves at A c + A' L, the row turning under the coast (measured
        on circle_clearance: 2.5e-5 m a period, the heading held 0.26 mm inside the margin). `now`:
        the rows at the measured state, the heading's without servos."""
        servo = self.task.servo
        if servo is None or servo.gains is None or servo.rates is None:
            self._heading_features = self._features(now[0], now[3], self.detect)
            return now[:3]
        assert terms.theta is not None
        L = servo.coast(st, terms.theta)
        c = self.clearance
        ahead = self._state_at(terms, st, L)
        c.set_state(ahead, terms.theta + L)
        d, A, drift, w = c.rows(ahead, self.detect)
        self._heading_features = self._features(d, w, self.detect)
        c.set_state(st, terms.theta)  # back to the measured state, for this step's rows
        return d, A, drift

    def _heading_bounds(self, terms: TaskTerms, st: ChainState, d: np.ndarray, drift: np.ndarray) -> np.ndarray:
        """(P,) [m/s] the bounds of the heading rows: -k (room) - (the heading's own rate) + its shortfall
        / T, -inf beyond the detection distance. y, the heading's distance (a floating obstacle's pair:
        against the obstacle where it is when the plant gets there, the settling time on); room the
        smaller of y and the measured d, less the margin; the heading's own rate the obstacles' drift
        and the row times the servo model's drift `drift` (n,) [rad/s]."""
        assert terms.theta is not None
        dh, Ah, drift_h = self._heading
        servo = self.task.servo
        y = dh.copy()
        moving = np.flatnonzero((drift_h != 0.0) & (dh < self.detect))  # pairs with a floating obstacle
        if servo is not None and moving.size:
            y[moving] += drift_h[moving] * servo.settling_time(st, terms.theta)
        rate = drift_h + Ah @ drift
        short = self._shortfall(self._heading_sent, y, self._heading_features)
        self._heading_sent = _Predicted(self._step, y, Ah, rate, self._heading_features)
        room = np.minimum(y, d) - self.margin
        return np.where(dh < self.detect, -self.k * room - rate + short / self.period, -np.inf)

    def _shortfall(self, sent: _Predicted | None, d: np.ndarray, features: dict[int, Feature]) -> np.ndarray:
        """(P,) [m] >= 0: how far each distance measured now, d (P,) [m] at the witnesses `features`,
        fell short of what the last step's rows predicted for it at the command then issued (zero where
        it did better, where the pair had no prediction or its witness jumped since)."""
        out = np.zeros_like(d)
        servo = self.task.servo
        if sent is None or sent.step != self._step - 1 or servo is None or servo.command is None:
            return out
        predicted = sent.d + (sent.row @ servo.command + sent.rate) * self.period
        for i, f in features.items():
            old = sent.features.get(i)
            if old is not None and not self._jumped(f, old):
                out[i] = max(predicted[i] - d[i], 0.0)
        return out

    def _features(self, d: np.ndarray, w: np.ndarray, reach: float) -> dict[int, Feature]:
        """The witnesses of the pairs nearer than `reach` [m] (distances d, fromtos w), at the state set last."""
        return self._witnesses(np.flatnonzero(d < reach), d, w)

    def _path_rows(
        self, terms: TaskTerms, st: ChainState, d: np.ndarray, short: np.ndarray
    ) -> list[tuple[float, np.ndarray, float]]:
        """The plant on its way to the heading. For each pair within LOOK_AHEAD of its margin and each
        time on the path the servo model predicts (this step's command c held one period, then zero;
        PATH periods on, the floating obstacles drifting at their measured twists): the distance d_p
        [m] there with c = 0 and its row per joint rate, n . (J_2 - J_1) R / T (R [s]: the joints'
        displacement there per unit command), so that d_p + row c T closes at most the fraction g of
        its room (none where d_p is already inside: c = 0 keeps every row met); the same for the
        pair's features kept in its bodies (today's witness, the one before it jumped: their plane
        distances), which the witness at the path's state may not be; each bound asks besides for the
        pair's measured shortfall `short` (P,) [m] (_shortfall) for each period the plant moves there
        (min(j, settling time / T)). The POOL rows with the least room (less that), least first."""
        servo = self.task.servo
        near = np.flatnonzero(d < self.margin + LOOK_AHEAD)
        if servo is None or servo.gains is None or servo.rates is None or not near.size:
            return []
        assert terms.theta is not None
        free, response = servo.path(st, terms.theta, PATH)
        c, T = self.clearance, servo.period
        moving = servo.settling_time(st, terms.theta) / T  # [periods] the plant moves on the free path
        P, n = len(c.pairs), len(terms.theta)
        sent = _Predicted(self._step, np.zeros(P), np.zeros((P, n)), np.zeros(P), {})
        out: list[tuple[float, np.ndarray, float]] = []
        for j, dtheta, R in zip(PATH, free, response):
            ahead = self._state_at(terms, st, dtheta)
            c.set_state(ahead, terms.theta + dtheta, ahead=j * T)
            dj, Aj, _, wj = c.rows(ahead, self.detect, near)
            witnesses = self._witnesses(near[dj[near] < self.detect], dj, wj)
            for i in map(int, near):
                if dj[i] >= self.detect:
                    continue
                witness = witnesses.get(i)
                if j == 1 and witness is not None:  # the plant one period on: measured at the next step
                    sent.d[i], sent.row[i], sent.features[i] = dj[i], Aj[i] @ R / T, witness
                extra = short[i] * min(j, moving) / T  # the shortfall of each period the plant moves
                out.append((float(dj[i]), Aj[i] @ R / T, extra))
                for f in (self._active.get(i), self._before.get(i)):
                    if f is not None and (witness is None or self._jumped(witness, f)):  # not the witness's row again
                        g, row, _ = self._plane_row(ahead, f)
                        out.append((g, row @ R / T, extra))
        c.set_state(st, terms.theta)  # back to the measured state, for this step's rows
        self._path_sent = sent
        out.sort(key=lambda r: r[0] - r[2] * T)
        return out[:POOL]

    def _state_at(self, terms: TaskTerms, st: ChainState, dtheta: np.ndarray) -> ChainState:
        """The analytical model's state with the joints turned by dtheta [rad] from the measured state
        and the base moved as zero momentum has it (Eq. 4, its matrices held at the measured state):
        its kinematics and K, what the geometry reads (ChainEvaluator.kinematic_state)."""
        assert terms.theta is not None and terms.Hb is not None and terms.Hm is not None
        xb = -np.linalg.solve(terms.Hb, terms.Hm @ dtheta)
        return self.task.eval.kinematic_state(st.base_p + xb[:3], so3_exp(xb[3:]) @ st.base_R, terms.theta + dtheta)

    def _remember(self, d: np.ndarray, measured: dict[int, Feature]) -> None:
        """Keep the witness (`measured`: _features at the measured state) of each pair within LOOK_AHEAD
        of its margin in its bodies' frames; where it jumped (another feature of the pair is now the
        closest, as a box turning face to face with another), remember the old one."""
        for i in map(int, np.flatnonzero(d < self.margin + LOOK_AHEAD)):
            f = measured.get(i)
            if f is None:
                continue
            old = self._active.get(i)
            if old is not None and self._jumped(f, old):
                self._before[i] = old
            self._active[i] = f
        for k in [k for k, f in self._before.items() if self._step - f.step > MEMORY]:
            del self._before[k]

    def _witnesses(self, pairs: np.ndarray, d: np.ndarray, w: np.ndarray) -> dict[int, Feature]:
        """Each of the pairs' witness (index -> Feature; distances d (P,) [m], fromtos w (P, 6)) fixed in
        its bodies at the state set last; none for a pair whose witness points coincide. All pairs in
        one stacked pass: numpy runs each item of a stack through the same BLAS call as the item alone
        (dot, gemv), so every feature is bit for bit the one pair's own arithmetic
        (tests/control/test_collision_avoidance.py); measured on circle_obstacles, about 70 pairs a
        step at nine states: 1.3 -> 0.7 ms a step."""
        if not pairs.size:
            return {}
        c = self.clearance
        b1, b2 = c.body1[pairs], c.body2[pairs]
        p1, p2 = w[pairs, :3], w[pairs, 3:]
        n = p2 - p1
        ln = np.sqrt((n[:, None, :] @ n[:, :, None])[:, 0, 0])  # each bit for bit np.linalg.norm of its row
        with np.errstate(divide="ignore", invalid="ignore"):  # coincident points: no feature, below
            n = np.where((d[pairs] >= 0)[:, None], n, -n) / ln[:, None]
        xmat, xpos = c.d.xmat.reshape(-1, 3, 3), c.d.xpos
        R1t, R2t = xmat[b1].transpose(0, 2, 1), xmat[b2].transpose(0, 2, 1)  # each R^T, as R.T of one body
        q1 = (R1t @ (p1 - xpos[b1])[:, :, None])[:, :, 0]
        n1 = (R1t @ n[:, :, None])[:, :, 0]
        q2 = (R2t @ (p2 - xpos[b2])[:, :, None])[:, :, 0]
        out = {}
        for k, (i, j1, j2) in enumerate(zip(pairs.tolist(), b1.tolist(), b2.tolist())):
            if ln[k] >= 1e-12:
                out[i] = Feature(j1, j2, q1[k], n1[k], q2[k], self._step)
        return out

    def _jumped(self, new: Feature, old: Feature) -> bool:
        moved = self.clearance.d.xmat[new.b2].reshape(3, 3) @ (new.p2 - old.p2)
        return math.sqrt(moved.dot(moved)) > JUMP

    def _look_ahead(self, terms: TaskTerms, st: ChainState, d: np.ndarray) -> None:
        """Find the features that become the closest if the plant keeps its measured rates for one
        approach time of the damper, H = T / g (a box turning towards another brings a new corner in
        faster than the row of the old one can see): pairs within LOOK_AHEAD of the margin are asked
        again at that state; a witness other than today's is remembered, so its row holds from now."""
        servo = self.task.servo
        near = np.flatnonzero(d < self.margin + LOOK_AHEAD)
        if servo is None or servo.rates is None or not near.size or terms.Hb is None or terms.Hm is None:
            return
        assert terms.theta is not None
        q, H = servo.rates, 1.0 / self.k
        ahead = self._state_at(terms, st, H * q)
        c = self.clearance
        c.set_state(ahead, terms.theta + H * q)
        d_ahead, w_ahead = np.full(len(c.pairs), self.detect), np.zeros((len(c.pairs), 6))
        for i in map(int, near):
            d_ahead[i], w_ahead[i] = c.distance(c.pairs[i].g1, c.pairs[i].g2, self.detect)
        for i, f in self._witnesses(near[d_ahead[near] < self.detect], d_ahead, w_ahead).items():
            now = self._active.get(i)
            if now is not None and self._jumped(f, now):
                self._before[i] = f
        c.set_state(st, terms.theta)  # back to the measured state, for this step's rows

    def _plane_row(self, st: ChainState, f: Feature) -> tuple[float, np.ndarray, float]:
        """A remembered feature at today's state: the distance g [m] of its point p2 from its plane (a lower
        bound on that point's distance to geom 1, convex, on the plane's far side), g's row per joint
        rate (n . (J_2(p2) - J_1(p1')), p1' = p2 - g n: the plane's point under p2, so that the plane's
        own turn adds nothing) and the floating obstacles' drift in it [m/s]."""
        c = self.clearance
        R1, R2 = c.d.xmat[f.b1].reshape(3, 3), c.d.xmat[f.b2].reshape(3, 3)
        n, p2 = R1 @ f.n, c.d.xpos[f.b2] + R2 @ f.p2
        g = float(n @ (p2 - (c.d.xpos[f.b1] + R1 @ f.p1)))
        p1 = p2 - g * n
        row = n @ (c.point_jacobian(st, f.b2, p2) - c.point_jacobian(st, f.b1, p1))
        return g, row, float(n @ (c.drift(f.b2, p2) - c.drift(f.b1, p1)))
