"""Distances between the robot's bodies, the target and the scenario's obstacles, and their rates.

The controller loads its own MuJoCo model from the run's MJCF file (plus the scenario's
obstacles) and keeps its own MjData, never the plant's. Each step it puts the
measured state into that data (base pose and joint angles; the target where the analytical
model puts it, rigid with end effector 0), runs ``mj_kinematics``, and asks
``mj_geomDistance`` for every checked pair of convex geoms: the signed distance d [m]
(negative: penetration depth) and the witness points p_1, p_2 (``fromto``). For convex
shapes dd/dt = n . (v_2 - v_1), n the unit normal from p_1 to p_2 and v_i the velocity of
p_i as a point of its body: linear in the joint rates through the analytical model's
spatial Jacobians, the base's motion of Eq. 4 included (:meth:`Clearance.rate_rows`).

The scenario's obstacles (any number, :func:`obstacles_of`) are added after the robot by
:func:`add_obstacles`, to the plant and to this model alike: a static one a world geom, a
free-floating one a free body (both models have the same qpos layout): each step the loop copies the
floating ones' measured poses and twists here (:meth:`Clearance.set_obstacles`); their motion enters
each row's bound as a drift, dd/dt = n . (J_2 - J_1) thetadot + n . (u_2 - u_1), u_i the obstacle's velocity
at the witness point (zero for the robot's points).

Geoms: the collision shapes the robot description states for its bodies (the packaged robots':
the base's box and mount capsules, every link's capsule, the target's box, mjspace.robot.collision;
a user MJCF's: its geoms in group 3, mjcf_reader), which replace those bodies' geoms in this
model; for a robot that states none, the MJCF's own boxes and capsules; and the obstacles.
Pairs: every two of them on different bodies, except pairs already closer than ``ADJACENT`` at
the run's start grasp: bodies that touch by construction (a link and its
neighbours, the wrists and the target they hold).
"""

from __future__ import annotations

import copy
import itertools
from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np

from ..errors import ConfigError
from ..model.evaluator import ChainState
from ..model.kinematics import ChainModel
from ..model.lie import cross_rows, mat_to_quat, quat_to_mat, skew, so3_exp
from ..robot.schema import RobotDescription
from ..scenario.checks import SIZES, obstacle_names
from ..scenario.checks import obstacle as check_obstacle
from ..scenario.settings import ObstacleSettings, obstacle_list
from . import broad_phase, model_cache
from .broad_phase import MARGIN

__all__ = [
    "Clearance",
    "Obstacle",
    "Pair",
    "ADJACENT",
    "CLEARANCE_RANGE",
    "SHAPES",
    "obstacles_of",
    "for_run",
    "add_obstacles",
    "floating_inertia",
]

ADJACENT = 0.02  # [m] pairs closer than this at the start grasp touch by construction: not checked
CLEARANCE_RANGE = 0.5  # [m] every run's clearance figures resolve distances up to this (farther: this)
SHAPES = {k: getattr(mujoco.mjtGeom, f"mjGEOM_{k.upper()}") for k in ("sphere", "capsule", "box")}  # kind -> type
SIZE_COUNT = {kind: k for kind, (k, _) in SIZES.items()}  # MuJoCo size numbers each kind uses
OBSTACLE_RGBA = {False: [0.45, 0.5, 0.6, 1.0], True: [0.8, 0.3, 0.2, 1.0]}  # static grey-blue, floating red


def obstacles_of(settings: ObstacleSettings | tuple[ObstacleSettings, ...]) -> tuple[Obstacle, ...]:
    """The scenario's obstacles (its [obstacle] table, none for kind "none", or its [[obstacle]]
    list), each named (its own name, else "obstacle<i>"). ConfigError for what the scenario checker
    rejects (checks.obstacle: an initial twist on a static obstacle, a size count its kind does not
    take, duplicate names), for settings built without the loader."""
    one = isinstance(settings, ObstacleSettings)
    listed = obstacle_list(settings)
    fields = ["obstacle"] if one else [f"obstacle[{i}]" for i in range(len(listed))]
    listed = tuple(check_obstacle(ob, f, "<dict>") for ob, f in zip(listed, fields))
    out = []
    for ob, name, field in zip(listed, obstacle_names(listed), fields):
        k = SIZE_COUNT[ob.kind]
        out.append(
            Obstacle(
                ob.kind,
                tuple(float(x) for x in ob.size[:k]),
                _vec3(ob.position),
                floating=ob.floating,
                velocity=_vec3(ob.velocity),
                angular_velocity=_vec3(ob.angular_velocity),
                mass=float(ob.mass),
                name=name,
                field=field,
            )
        )
    return tuple(out)


def _vec3(v) -> tuple[float, float, float]:
    x, y, z = (float(c) for c in v)
    return (x, y, z)


def floating_inertia(ob: Obstacle) -> np.ndarray:
    """(3,) principal moments [kg m^2] of a uniform obstacle of mass ob.mass about its centre, its
    axes those of its geom (MuJoCo's own inertia of the shape)."""
    spec = mujoco.MjSpec()
    spec.compiler.inertiafromgeom = mujoco.mjtInertiaFromGeom.mjINERTIAFROMGEOM_TRUE
    body = spec.worldbody.add_body()
    body.add_freejoint()
    body.add_geom(type=SHAPES[ob.kind], size=_size3(ob.size), mass=ob.mass)
    return spec.compile().body_inertia[1].copy()


def _size3(size: tuple[float, ...]) -> np.ndarray:
    out = np.zeros(3)
    out[: len(size)] = size
    return out


def add_obstacles(spec: mujoco.MjSpec, obstacles: tuple[Obstacle, ...]) -> None:
    """Add the obstacles to a model's spec after everything in it: a static one as a world geom, a
    floating one as a body with a free joint and the mass and inertia of its shape; each geom named
    after the obstacle (Obstacle.label), out of contact (contype 0), drawn (group 2). ConfigError
    for a name the model already gives a body or a geom (the logs' pair names must be unique)."""
    taken = {b.name for b in spec.bodies} | {g.name for g in spec.geoms}
    for i, ob in enumerate(obstacles):
        name = ob.label(i)
        if name in taken:
            raise ConfigError(
                f"{ob.field}.name", f"{name!r} already names a body or geom of the robot's model", "another name"
            )
        taken.add(name)
        geom = dict(name=name, type=SHAPES[ob.kind], size=_size3(ob.size), contype=0, conaffinity=0, group=2)
        geom["rgba"] = OBSTACLE_RGBA[ob.floating]
        if not ob.floating:
            spec.worldbody.add_geom(pos=ob.pos, quat=ob.quat, **geom)
            continue
        body = spec.worldbody.add_body(
            name=name,
            pos=ob.pos,
            quat=ob.quat,
            mass=ob.mass,
            inertia=floating_inertia(ob),
            ipos=[0.0, 0.0, 0.0],
            iquat=[1.0, 0.0, 0.0, 0.0],
            explicitinertial=True,  # centre at its origin
        )
        body.add_freejoint(name=name)
        body.add_geom(**geom)


def for_run(
    chain: ChainModel,
    model_path: str | Path,
    settings: ObstacleSettings | tuple[ObstacleSettings, ...],
    st: ChainState,
    theta0: np.ndarray,
    compiled: bool = False,
) -> tuple[Clearance, list[str]]:
    """The run's geometry model, its pairs chosen at the start state `st`, theta0 [rad]; and the
    names of the pairs left out (touching at the start); `compiled`: Clearance's."""
    c = Clearance(chain, model_path, obstacles_of(settings), compiled=compiled)
    c.set_state(st, theta0)
    return c, c.choose_pairs()


@dataclass(frozen=True)
class Obstacle:
    """An obstacle: kind (sphere | capsule | box), MuJoCo size [m] (sphere: radius; capsule:
    radius, half-length along its z; box: half extents), position [m] and attitude [w, x, y, z]
    (floating: at the start); floating: a free body with that initial velocity [m/s] and angular
    velocity [rad/s] (inertial frame) and mass [kg]."""

    kind: str
    size: tuple[float, ...]
    pos: tuple[float, float, float]
    quat: tuple[float, float, float, float] = (1.0, 0.0, 0.0, 0.0)
    floating: bool = False
    velocity: tuple[float, float, float] = (0.0, 0.0, 0.0)
    angular_velocity: tuple[float, float, float] = (0.0, 0.0, 0.0)
    mass: float = 10.0
    name: str = ""  # its geom's (and floating: body's) name; "": "obstacle<i>", i its place in the list
    field: str = "obstacle"  # the scenario field it came from, for messages ("obstacle[1]")

    def label(self, i: int) -> str:
        """Its name in the models and the logs, i its place in the scenario's list."""
        return self.name or f"obstacle{i}"


@dataclass(frozen=True)
class Pair:
    """Two checked geoms (MuJoCo ids in the controller's model) and what they are, for the logs."""

    g1: int
    g2: int
    name: str  # e.g. "left/link4 - target"


class Clearance:
    """The controller's geometry: distances and their joint-rate rows at a measured state."""

    def __init__(
        self,
        chain: ChainModel,
        model_path: str | Path,
        obstacles: tuple[Obstacle, ...] = (),
        xml: str | None = None,
        compiled: bool = False,
    ):
        """The geometry of the MJCF at `model_path` (or its text `xml`) plus `obstacles`; `compiled`:
        the pairs pruned by their bounding capsules (compiled, broad_phase), else by their spheres."""
        shapes = chain.robot.collision_shapes()  # none: the MJCF's own geoms stay
        self.declared = bool(shapes)

        def build() -> mujoco.MjModel:
            spec = mujoco.MjSpec.from_string(xml) if xml is not None else mujoco.MjSpec.from_file(str(model_path))
            _use_declared_shapes(spec, chain.robot)
            add_obstacles(spec, obstacles)
            return spec.compile()

        key = model_cache.key(Path(model_path) if xml is None else xml, ("clearance", shapes, tuple(obstacles)))
        self.m = model_cache.compiled(key, build)
        self.d = mujoco.MjData(self.m)
        self.chain = chain
        m = self.m
        names = chain.robot.joint_names()
        self._qadr = np.array([m.jnt_qposadr[m.joint(nm).id] for nm in names])
        robot = chain.robot
        base, target = m.body(robot.base.name).id, m.body(robot.target.name).id
        self._base_adr = m.jnt_qposadr[m.body_jntadr[base]]  # their free joints
        self._target_adr = m.jnt_qposadr[m.body_jntadr[target]]
        # MuJoCo body id -> where its motion comes from: -1 base, k >= 0 link k (stacked joint
        # index of the joint that moves it), n: the target (rigid with arm 0's last link)
        n = chain.n
        self._body_of: dict[int, int] = {base: -1, target: n}
        k = 0
        for arm in robot.arms:
            for joint in arm.joints:
                self._body_of[m.body(joint.body).id] = k
                k += 1
        self._arm_of = np.repeat(np.arange(len(chain.slices)), [s.stop - s.start for s in chain.slices])
        # which joints move body k = 0 .. n (the links, then the target) in the table of twist Jacobians
        # (rows: 0 nothing, 1 the base, 2 + k body k) that rows() builds once per call
        self._moves = np.array([self._moved_by(k) for k in range(n + 1)]).reshape(n + 1, n)
        self._row = np.zeros(m.nbody, dtype=int)
        for body, k in self._body_of.items():
            self._row[body] = 1 if k < 0 else 2 + k
        # the floating obstacles' bodies, free-joint qpos and dof addresses, and their measured twists
        self._obs_geom = {m.geom(ob.label(i)).id for i, ob in enumerate(obstacles)}
        self._obs_body = [m.body(ob.label(i)).id for i, ob in enumerate(obstacles) if ob.floating]
        self._obs_qadr = [int(m.jnt_qposadr[m.body_jntadr[b]]) for b in self._obs_body]
        self._obs_qpos = np.array([[*ob.pos, *ob.quat] for ob in obstacles if ob.floating]).reshape(-1, 7)
        self._obs_twist = np.array([[*ob.velocity, *ob.angular_velocity] for ob in obstacles if ob.floating])
        self._obs_twist = self._obs_twist.reshape(-1, 6)
        self.geoms = self._checked_geoms()
        # each geom's bounding capsule and the compiled bounds, or None: the bounding spheres (broad_phase)
        self._capsules = broad_phase.bounding_capsules(m)
        self._kernels = broad_phase.kernels() if compiled else None
        self.pairs: list[Pair] = []
        self._g1 = self._g2 = np.zeros(0, dtype=int)  # the pairs' geom ids
        self._gg: list[tuple[int, int]] = []  # the same as python ints
        self.body1 = self.body2 = np.zeros(0, dtype=int)  # the pairs' MuJoCo body ids
        self._floating_bodies = set(self._obs_body)

    def _moved_by(self, k: int) -> np.ndarray:
        """(n,) bool: the joints whose rates move body k (link k; k = n: the target, rigid with arm
        0's last link), the base aside."""
        n = self.chain.n
        arm = self._arm_of[min(k, n - 1)] if k < n else 0
        last = k if k < n else self.chain.slices[0].stop - 1
        return (self._arm_of == arm) & (np.arange(n) <= last)

    def _checked_geoms(self) -> list[int]:
        m = self.m
        out = []
        for g in range(m.ngeom):
            body = int(m.geom_bodyid[g])
            if body == 0 or body in self._obs_body:  # the world: the obstacles only
                if g in self._obs_geom:
                    out.append(g)
            elif body in self._body_of and (
                self.declared  # the robot description's shapes, the only geoms left on its bodies
                or int(m.geom_type[g]) in (int(mujoco.mjtGeom.mjGEOM_BOX), int(mujoco.mjtGeom.mjGEOM_CAPSULE))
            ):
                out.append(g)
        return out

    def label(self, g: int) -> str:
        """A checked geom's name in the logs: its own MJCF name, else its body's, with its place among
        that body's checked geoms where the body has several (the base: "base[0]" its box,
        "base[1]", "base[2]" the shoulder capsules), so every pair's name is unique."""
        m = self.m
        if m.geom(g).name:
            return m.geom(g).name
        body = int(m.geom_bodyid[g])
        mine = [h for h in self.geoms if int(m.geom_bodyid[h]) == body]
        name = m.body(body).name
        return name if len(mine) == 1 else f"{name}[{mine.index(g)}]"

    def set_state(self, st: ChainState, theta: np.ndarray, ahead: float = 0.0) -> None:
        """Put the measured state into the controller's own MjData and run mj_kinematics; with `ahead`
        [s], the floating obstacles where their measured twists take them in that time."""
        q = self.d.qpos
        quats = mat_to_quat(st.base_R), mat_to_quat(st.target_R)  # one matrix each: its fast path
        q[self._base_adr : self._base_adr + 3] = st.base_p
        q[self._base_adr + 3 : self._base_adr + 7] = quats[0]
        q[self._qadr] = theta
        q[self._target_adr : self._target_adr + 3] = st.target_p
        q[self._target_adr + 3 : self._target_adr + 7] = quats[1]
        for adr, pose, twist in zip(self._obs_qadr, self._obs_qpos, self._obs_twist):
            q[adr : adr + 7] = pose
            if ahead:
                q[adr : adr + 3] += ahead * twist[:3]
                q[adr + 3 : adr + 7] = mat_to_quat(so3_exp(ahead * twist[3:]) @ quat_to_mat(pose[3:]))
        mujoco.mj_kinematics(self.m, self.d)

    @property
    def floating(self) -> int:
        """How many floating obstacles the model has."""
        return len(self._obs_body)

    def set_obstacles(self, qpos: np.ndarray, twist: np.ndarray) -> None:
        """The floating obstacles' measured poses (k, 7) [m; w, x, y, z] and twists (k, 6) [m/s of the
        centre, rad/s; inertial frame], used from the next set_state on."""
        self._obs_qpos = np.array(qpos, dtype=float).reshape(-1, 7)
        self._obs_twist = np.array(twist, dtype=float).reshape(-1, 6)

    def drift(self, body: int, p: np.ndarray) -> np.ndarray:
        """(3,) velocity [m/s] of the point p [m] of a floating obstacle's body at its measured twist;
        zero for any other body (the robot's points move with the joint rates only, a static
        obstacle not at all)."""
        if body not in self._floating_bodies:
            return np.zeros(3)
        return self._drifts(np.array([body]), np.asarray(p, float)[None])[0]

    def replica(self) -> Clearance:
        """The same geometry and checked pairs with an MjData of its own (for the logs' figures on
        another thread: set_qpos, distances), this one's data left alone."""
        twin = copy.copy(self)
        twin.d = mujoco.MjData(self.m)
        return twin

    def set_qpos(self, qpos: np.ndarray) -> None:
        """Put a plant state (MuJoCo qpos of the same MJCF; the obstacles add none) into this
        model's own MjData: the figures of the logs and of `validate`."""
        self.d.qpos[:] = qpos
        mujoco.mj_kinematics(self.m, self.d)

    def distances(self, distmax: float) -> np.ndarray:
        """(P,) every checked pair's signed distance [m] at the state set last (distmax if farther)."""
        d, m, data, gg = np.full(len(self.pairs), distmax), self.m, self.d, self._gg
        for i in np.flatnonzero(self.within(distmax)).tolist():  # python ints: the cheapest call
            d[i] = mujoco.mj_geomDistance(m, data, gg[i][0], gg[i][1], distmax, None)
        return d

    def closest(self, distmax: float, low: np.ndarray | None) -> tuple[np.ndarray, int, float]:
        """The logs' figures at the state set last, from each pair's smallest distance so far `low`
        (P,) [m] (None: none yet): that smallest distance with this state's, the closest pair's index
        and its distance [m] (distmax if farther); bit for bit np.minimum(low, d), np.argmin(d) and
        d[argmin] of d = distances(distmax). Measured: the pair of smallest bound, then those whose
        bound could put them below it or below their own minimum so far (broad_phase.unsettled);
        the others change neither figure and keep distmax in the returned minimum's input."""
        if low is None or self._kernels is None:  # the first state, or the spheres' bounds: every pair in reach
            d = self.distances(distmax)
            i = int(np.argmin(d))
            return (d if low is None else np.minimum(low, d)), i, float(d[i])
        d, m, data, gg = np.full(len(self.pairs), distmax), self.m, self.d, self._gg
        b = self.bounds()
        first = int(np.argmin(b))
        d[first] = near = mujoco.mj_geomDistance(m, data, gg[first][0], gg[first][1], distmax, None)
        for i in self._kernels.unsettled(b, low, distmax, near, first).tolist():
            d[i] = mujoco.mj_geomDistance(m, data, gg[i][0], gg[i][1], distmax, None)
        i = int(np.argmin(d))
        return np.minimum(low, d), i, float(d[i])

    def within(self, distmax: float) -> np.ndarray:
        """(P,) bool: the pairs whose bounds are closer than distmax + broad_phase.MARGIN (the others
        are farther than distmax, and mj_geomDistance would return distmax for them)."""
        return self.bounds() < distmax + MARGIN

    def bounds(self) -> np.ndarray:
        """(P,) [m] a lower bound of each pair's distance at the state set last (negative: they may
        overlap): their bounding capsules' distance, or their bounding spheres' (broad_phase)."""
        if self._kernels is None:
            return broad_phase.sphere_gaps(self.d.geom_xpos, self.m.geom_rbound, self._g1, self._g2)
        return self._kernels.pair_bounds(self.d.geom_xpos, self.d.geom_xmat, *self._capsules, self._g1, self._g2)

    def choose_pairs(self) -> list[str]:
        """Check every two geoms on different bodies but those that touch at the state set last (the
        run's start); returns the names of the pairs left out."""
        m, left_out = self.m, []
        self.pairs = []
        for g1, g2 in itertools.combinations(self.geoms, 2):
            b1, b2 = int(m.geom_bodyid[g1]), int(m.geom_bodyid[g2])
            if b1 == b2:
                continue
            name = f"{self.label(g1)} - {self.label(g2)}"
            d, _ = self.distance(g1, g2, 1.0)
            if d < ADJACENT:
                left_out.append(name)
            else:
                self.pairs.append(Pair(g1, g2, name))
        self._g1 = np.array([p.g1 for p in self.pairs], dtype=int)
        self._g2 = np.array([p.g2 for p in self.pairs], dtype=int)
        self._gg = [(p.g1, p.g2) for p in self.pairs]
        self.body1, self.body2 = m.geom_bodyid[self._g1].astype(int), m.geom_bodyid[self._g2].astype(int)
        if self._kernels is not None:  # loads the compiled bounds now (0.1-0.2 s a process), not in a run's step
            self.bounds()
        return left_out

    def distance(self, g1: int, g2: int, distmax: float) -> tuple[float, np.ndarray]:
        """Signed distance [m] (distmax if farther) and fromto (6,): witness points on g1, g2."""
        fromto = np.zeros(6)
        d = mujoco.mj_geomDistance(self.m, self.d, g1, g2, distmax, fromto)
        return float(d), fromto

    def point_jacobian(self, st: ChainState, body: int, p: np.ndarray) -> np.ndarray:
        """(3, n): velocity [m/s] of the point p [m] fixed to MuJoCo body `body` per joint rate,
        the base moving as Eq. 4 says (zero momentum); zero rows for a world (obstacle) body."""
        row, n = self._row[body], self.chain.n
        if row == 0:
            Js = np.zeros((6, n))
        elif row == 1:
            Js = -st.K
        else:  # bit for bit row `row` of _twist_jacobians, without building the others
            Js = -st.K + np.where(self._moves[row - 2][None, :], st.Xi.T, 0.0)
        return Js[:3] - skew(p) @ Js[3:]

    def _twist_jacobians(self, st: ChainState) -> np.ndarray:
        """(n + 3, 6, n): each body's spatial twist [m/s at the origin; rad/s] per joint rate, by
        row (self._row): 0 no motion (the world and the obstacles), 1 the base (Eq. 4: -K), 2 + k
        link k and n + 2 the target (the base's twist plus the columns of Xi that move them)."""
        n = self.chain.n
        links = -st.K[None] + np.where(self._moves[:, None, :], st.Xi.T[None], 0.0)
        return np.concatenate([np.zeros((1, 6, n)), -st.K[None], links])

    def rows(
        self, st: ChainState, distmax: float, only: np.ndarray | None = None
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Per pair: distance d (P,) [m], the row dd/dt per joint rate (P, n) [m/rad], the part of dd/dt
        the floating obstacles' own motion adds (P,) [m/s], witness points (P, 6); a pair farther than
        distmax has d = distmax, a zero row and no drift. The distances one mj_geomDistance per pair
        within its bounding spheres' reach; the rows at once for every pair nearer than distmax.
        only: the pair indices to measure (None: all); the others are left as if farther."""
        P, n = len(self.pairs), self.chain.n
        d, A, w, u = np.full(P, distmax), np.zeros((P, n)), np.zeros((P, 6)), np.zeros(P)
        m, data, gg = self.m, self.d, self._gg
        reach = self.within(distmax)
        if only is not None:
            reach = reach & (np.bincount(only, minlength=P) > 0)  # (np.isin: 35 us more a call)
        for i in np.flatnonzero(reach).tolist():
            d[i] = mujoco.mj_geomDistance(m, data, gg[i][0], gg[i][1], distmax, w[i])  # witness points into w[i]
        near = np.flatnonzero(d < distmax)
        if not near.size:
            return d, A, u, w
        p1, p2 = w[near, :3], w[near, 3:]
        g1, g2 = self._g1[near], self._g2[near]
        nrm = p2 - p1
        ln = np.sqrt((nrm[:, None, :] @ nrm[:, :, None])[:, 0, 0])  # each bit for bit np.linalg.norm of its row
        for j in np.flatnonzero(ln < 1e-12):  # touching: the normal from the centres
            nrm[j] = self.d.geom_xpos[g2[j]] - self.d.geom_xpos[g1[j]]
            ln[j] = np.linalg.norm(nrm[j])
        # from geom 1 to geom 2 (penetrating: fromto reversed)
        nrm = np.where((d[near] >= 0)[:, None], nrm / ln[:, None], -nrm / ln[:, None])
        b1, b2 = self.m.geom_bodyid[g1], self.m.geom_bodyid[g2]
        T = self._twist_jacobians(st)
        J1, J2 = T[self._row[b1]], T[self._row[b2]]  # (near, 6, n)
        V1 = J1[:, :3] - skew(p1) @ J1[:, 3:]  # each point's velocity per joint rate
        V2 = J2[:, :3] - skew(p2) @ J2[:, 3:]
        A[near] = (nrm[:, None, :] @ (V2 - V1))[:, 0]
        if self._obs_body:
            du = self._drifts(b2, p2) - self._drifts(b1, p1)
            u[near] = (nrm[:, None, :] @ du[:, :, None])[:, 0, 0]
        return d, A, u, w

    def _drifts(self, bodies: np.ndarray, p: np.ndarray) -> np.ndarray:
        """(k, 3): drift of each point p[j] of body bodies[j] [m/s] (zero off the floating obstacles)."""
        out = np.zeros((len(bodies), 3))
        for k, body in enumerate(self._obs_body):
            on = bodies == body
            if on.any():
                v, w = self._obs_twist[k, :3], self._obs_twist[k, 3:]
                out[on] = v + cross_rows(w, p[on] - self.d.xpos[body])
        return out


def _use_declared_shapes(spec: mujoco.MjSpec, robot: RobotDescription) -> None:
    """Replace the geoms of the robot's bodies in this (controller-private) spec by the collision
    shapes its description states, in order (the kinematics do not depend on geoms)."""
    for body_name, shapes in robot.collision_shapes():
        body = spec.body(body_name)
        for g in list(body.geoms):
            spec.delete(g)
        for sh in shapes:
            geom = body.add_geom(type=SHAPES[sh.kind], size=_size3(sh.size), contype=0, conaffinity=0, group=3)
            if sh.fromto is not None:
                geom.fromto = np.asarray(sh.fromto, float)
            else:
                geom.pos, geom.quat = np.asarray(sh.pos, float), np.asarray(sh.quat, float)
