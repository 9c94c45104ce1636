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

A free-floating obstacle is a free body in the plant and in this model alike (added after the
robot by :func:`add_obstacles`, so both have the same qpos layout): each step the loop copies its
measured pose and twist here (:meth:`Clearance.set_obstacles`); its motion enters each row's
bound as a drift, dd/dt = n . (J_2 - J_1) thetadot + n . (u_2 - u_1), u_i the obstacle's velocity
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

import itertools
from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np

from ..errors import ConfigError
from ..model.evaluator import ChainState
from ..model.kinematics import ChainModel
from ..model.lie import mat_to_quat
from ..robot.schema import RobotDescription
from ..scenario.settings import ObstacleSettings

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
SHAPES = {
    "sphere": mujoco.mjtGeom.mjGEOM_SPHERE,
    "capsule": mujoco.mjtGeom.mjGEOM_CAPSULE,
    "box": mujoco.mjtGeom.mjGEOM_BOX,
}


def obstacles_of(settings: ObstacleSettings) -> tuple[Obstacle, ...]:
    """The scenario's [obstacle] table as obstacles (none for kind "none"). ConfigError for an
    initial twist on a static obstacle."""
    if settings.kind == "none":
        return ()
    v, w = _vec3(settings.velocity), _vec3(settings.angular_velocity)
    if not settings.floating and any(v + w):
        raise ConfigError(
            "obstacle.velocity",
            f"a static obstacle cannot move (velocity {list(v)} m/s, angular_velocity {list(w)} rad/s)",
            "obstacle.floating = true for a drifting obstacle, or zero velocities",
        )
    k = {"sphere": 1, "capsule": 2, "box": 3}[settings.kind]
    size = tuple(float(x) for x in settings.size[:k])
    return (
        Obstacle(
            settings.kind,
            size,
            _vec3(settings.position),
            floating=settings.floating,
            velocity=v,
            angular_velocity=w,
            mass=float(settings.mass),
        ),
    )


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
    floating one as a body "obstacle<i>" with a free joint and the mass and inertia of its shape;
    each geom named "obstacle<i>", out of contact (contype 0)."""
    for i, ob in enumerate(obstacles):
        geom = dict(name=f"obstacle{i}", type=SHAPES[ob.kind], size=_size3(ob.size), contype=0, conaffinity=0)
        if not ob.floating:
            spec.worldbody.add_geom(pos=ob.pos, quat=ob.quat, **geom)
            continue
        body = spec.worldbody.add_body(
            name=f"obstacle{i}",
            pos=ob.pos,
            quat=ob.quat,
            mass=ob.mass,
            inertia=floating_inertia(ob),
            ipos=[0.0, 0.0, 0.0],
            iquat=[1.0, 0.0, 0.0, 0.0],
            explicitinertial=True,  # centre at its origin
        )
        body.add_freejoint(name=f"obstacle{i}")
        body.add_geom(group=2, rgba=[0.8, 0.3, 0.2, 1.0], **geom)


def for_run(
    chain: ChainModel, model_path: str | Path, settings: ObstacleSettings, st: ChainState, theta0: np.ndarray
) -> tuple[Clearance, list[str]]:
    """The run's geometry model, its pairs chosen at the start state `st`, theta0 [rad]; and the
    names of the pairs left out (touching at the start)."""
    c = Clearance(chain, model_path, obstacles_of(settings))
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


@dataclass(frozen=True)
class Pair:
    """Two checked geoms (MuJoCo ids in the controller's model) and what they are, for the logs."""

    g1: int
    g2: int
    name: str  # e.g. "left/link4 - target"


class Clearance:
    """The controller's geometry: distances and their joint-rate rows at a measured state."""

    def __init__(
        self, chain: ChainModel, model_path: str | Path, obstacles: tuple[Obstacle, ...] = (), xml: str | None = None
    ):
        """The geometry of the MJCF at `model_path` (or its text `xml`) plus `obstacles`."""
        spec = mujoco.MjSpec.from_string(xml) if xml is not None else mujoco.MjSpec.from_file(str(model_path))
        self.declared = bool(chain.robot.collision_shapes())
        if self.declared:
            _use_declared_shapes(spec, chain.robot)
        add_obstacles(spec, obstacles)
        self.m = spec.compile()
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
        # the floating obstacles' bodies, free-joint qpos and dof addresses, and their measured twists
        self._obs_body = [m.body(f"obstacle{i}").id for i, ob in enumerate(obstacles) if ob.floating]
        self._obs_qadr = [int(m.jnt_qposadr[m.body_jntadr[b]]) for b in self._obs_body]
        self._obs_qpos = np.array([[*ob.pos, *ob.quat] for ob in obstacles if ob.floating]).reshape(-1, 7)
        self._obs_twist = np.array([[*ob.velocity, *ob.angular_velocity] for ob in obstacles if ob.floating])
        self._obs_twist = self._obs_twist.reshape(-1, 6)
        self.geoms = self._checked_geoms()
        self.pairs: list[Pair] = []
        self._g1 = self._g2 = np.zeros(0, dtype=int)  # the pairs' geom ids

    def _checked_geoms(self) -> list[int]:
        m = self.m
        out = []
        for g in range(m.ngeom):
            body = int(m.geom_bodyid[g])
            cls = m.geom(g).name
            if body == 0 or body in self._obs_body:  # the world: the obstacles only
                if cls.startswith("obstacle"):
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

    def set_state(self, st: ChainState, theta: np.ndarray) -> None:
        """Put the measured state into the controller's own MjData and run mj_kinematics."""
        q = self.d.qpos
        q[self._base_adr : self._base_adr + 3] = st.base_p
        q[self._base_adr + 3 : self._base_adr + 7] = mat_to_quat(st.base_R)
        q[self._qadr] = theta
        q[self._target_adr : self._target_adr + 3] = st.target_p
        q[self._target_adr + 3 : self._target_adr + 7] = mat_to_quat(st.target_R)
        for adr, pose in zip(self._obs_qadr, self._obs_qpos):
            q[adr : adr + 7] = pose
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
        if body not in self._obs_body:
            return np.zeros(3)
        k = self._obs_body.index(body)
        v, w = self._obs_twist[k, :3], self._obs_twist[k, 3:]
        return v + np.cross(w, p - self.d.xpos[body])

    def set_qpos(self, qpos: np.ndarray) -> None:
        """Put a plant state (MuJoCo qpos of the same MJCF; the obstacles add none) into this
        model's own MjData: the figures of the logs and of `validate`."""
        self.d.qpos[:] = qpos
        mujoco.mj_kinematics(self.m, self.d)

    def distances(self, distmax: float) -> np.ndarray:
        """(P,) every checked pair's signed distance [m] at the state set last (distmax if farther)."""
        d = np.full(len(self.pairs), distmax)
        for i in np.flatnonzero(self._within(distmax)):
            d[i] = self.distance(self.pairs[i].g1, self.pairs[i].g2, distmax)[0]
        return d

    def _within(self, distmax: float) -> np.ndarray:
        """(P,) bool: the pairs whose bounding spheres are closer than distmax (the others are
        farther, and mj_geomDistance would return distmax for them)."""
        x, r = self.d.geom_xpos, self.m.geom_rbound
        gap = np.linalg.norm(x[self._g1] - x[self._g2], axis=1) - r[self._g1] - r[self._g2]
        return gap < distmax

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
        return left_out

    def distance(self, g1: int, g2: int, distmax: float) -> tuple[float, np.ndarray]:
        """Signed distance [m] (distmax if farther) and fromto (6,): witness points on g1, g2."""
        fromto = np.zeros(6)
        d = mujoco.mj_geomDistance(self.m, self.d, g1, g2, distmax, fromto)
        return float(d), fromto

    def point_jacobian(self, st: ChainState, body: int, p: np.ndarray) -> np.ndarray:
        """(3, n): velocity [m/s] of the point p [m] fixed to MuJoCo body `body` per joint rate,
        the base moving as Eq. 4 says (zero momentum); zero rows for a world (obstacle) body."""
        n = self.chain.n
        k = self._body_of.get(body)
        if k is None:
            return np.zeros((3, n))
        Js = -st.K  # (6, n) spatial twist of the base per joint rate
        if k >= 0:
            arm = self._arm_of[min(k, n - 1)] if k < n else 0
            last = k if k < n else self.chain.slices[0].stop - 1
            mask = (self._arm_of == arm) & (np.arange(n) <= last)
            Js = Js + np.where(mask[None, :], st.Xi.T, 0.0)
        return Js[:3] - _skew(p) @ Js[3:]

    def rows(self, st: ChainState, distmax: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Per pair: distance d (P,) [m], the row dd/dt per joint rate (P, n) [m/rad], the part of dd/dt
        the floating obstacles' own motion adds (P,) [m/s], witness points (P, 6); a pair farther than
        distmax has d = distmax, a zero row and no drift."""
        P, n = len(self.pairs), self.chain.n
        d, A, w, u = np.full(P, distmax), np.zeros((P, n)), np.zeros((P, 6)), np.zeros(P)
        m = self.m
        for i in np.flatnonzero(self._within(distmax)):
            pr = self.pairs[i]
            di, ft = self.distance(pr.g1, pr.g2, distmax)
            d[i], w[i] = di, ft
            if di >= distmax:
                continue
            nrm = ft[3:] - ft[:3]
            ln = np.linalg.norm(nrm)
            if ln < 1e-12:  # touching: the normal from the centres
                nrm = self.d.geom_xpos[pr.g2] - self.d.geom_xpos[pr.g1]
                ln = np.linalg.norm(nrm)
            nrm = nrm / ln if di >= 0 else -nrm / ln  # from geom 1 to geom 2 (penetrating: fromto reversed)
            b1, b2 = int(m.geom_bodyid[pr.g1]), int(m.geom_bodyid[pr.g2])
            J1 = self.point_jacobian(st, b1, ft[:3])
            J2 = self.point_jacobian(st, b2, ft[3:])
            A[i] = nrm @ (J2 - J1)
            if self._obs_body:
                u[i] = nrm @ (self.drift(b2, ft[3:]) - self.drift(b1, ft[:3]))
        return d, A, u, w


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


def _skew(v: np.ndarray) -> np.ndarray:
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])
