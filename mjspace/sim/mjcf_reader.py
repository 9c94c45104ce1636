"""Bring your own robot: an MJCF file that follows the convention -> a RobotDescription.

The convention (README "Bring your own robot"):

- a body ``base`` with a free joint, child of the world: the free-floating base;
- N serial chains of bodies below the base, one hinge joint per body; the last body of
  chain <arm> carries a site ``<arm>/ee`` (the end effector). Arms may differ in length;
- a body ``target`` with a free joint, child of the world, carrying a site
  ``target/grasp_<arm>`` per arm (the grasp frame tTe);
- one weld equality per arm between ``<arm>/ee`` and ``target/grasp_<arm>``;
- one named joint-rate actuator per joint (a velocity servo: force = kv (ctrl - qdot));
- zero gravity, and no other bodies (their mass would be missing from the analytical model).
  A joint's armature (the drive's reflected rotor inertia) is read: it adds to the
  joint-space inertia, not to the momentum (mjspace.robot.description).

A file that breaks it raises :class:`~mjspace.errors.ModelError` naming what is missing.

What is read are constants only, as MuJoCo compiled them: body offsets and orientations,
joint axes, positions, reference angles and armature, inertials (principal moments and their frame),
site poses. Kinematics, momentum and manipulability are computed from them in numpy by
the analytical model, so the model-vs-MuJoCo checks remain two independent computations.
"""

from __future__ import annotations

from pathlib import Path

import mujoco
import numpy as np

from ..errors import ModelError
from ..model.lie import invert_transform, make_transform, quat_to_mat
from ..robot.description import ROBOT_NAMES, packaged_robot
from ..robot.schema import ArmDescription, BodyDescription, CollisionShape, Inertial, Joint, RobotDescription
from .mjcf import ROBOT_FILE, SCENE_FILE, robot_dir

__all__ = ["read_robot", "robot_from_model", "load_robot"]

_AXIS_TOL = 1e-12  # an axis this close to +z (and a joint position this close to 0) is taken as exact


def read_robot(path: str | Path) -> RobotDescription:
    """Load an MJCF file and read its robot description (ModelError if it breaks the convention)."""
    path = Path(path)
    if not path.exists():
        raise ModelError(f"robot MJCF {path} does not exist")
    try:
        model = mujoco.MjModel.from_xml_path(str(path))
    except ValueError as exc:
        raise ModelError(f"MuJoCo could not load {path}: {exc}") from None
    return robot_from_model(model, source=str(path))


def _name(m: mujoco.MjModel, kind: mujoco.mjtObj, i: int) -> str:
    return mujoco.mj_id2name(m, kind, i) or ""


def _axis_frame(axis: np.ndarray, pos: np.ndarray) -> np.ndarray:
    """A transform E whose z axis is `axis` and whose origin is `pos` (identity when they are z and 0)."""
    a = axis / np.linalg.norm(axis)
    if np.abs(a - [0.0, 0.0, 1.0]).max() <= _AXIS_TOL:
        R = np.eye(3)
    elif np.abs(a + [0.0, 0.0, 1.0]).max() <= _AXIS_TOL:
        R = np.diag([1.0, -1.0, -1.0])  # half a turn about x
    else:  # the shortest rotation taking z to a (Rodrigues)
        v = np.cross([0.0, 0.0, 1.0], a)
        c = float(a[2])
        K = np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])
        R = np.eye(3) + K + K @ K / (1.0 + c)
    p = np.zeros(3) if np.abs(pos).max() <= _AXIS_TOL else np.asarray(pos, float)
    return make_transform(R, p)


def _joint_range(m: mujoco.MjModel, j: int) -> tuple[float, float]:
    """The joint's range [rad] as the MJCF gives it, limited or not (in qpos, which is the joint
    angle theta: MuJoCo turns the body by qpos - qpos0 and the reader's offset is -qpos0);
    (-inf, inf) if it gives none."""
    lo, hi = (float(x) for x in m.jnt_range[j])
    if lo == 0.0 and hi == 0.0:
        return (-np.inf, np.inf)
    return (lo, hi)


def _body_inertial(m: mujoco.MjModel, b: int, E: np.ndarray | None = None) -> Inertial:
    """Body b's inertial in its body frame, or in the frame E (pose in the body frame) if given."""
    Ri = quat_to_mat(m.body_iquat[b])
    I = Ri @ np.diag(m.body_inertia[b]) @ Ri.T
    c = m.body_ipos[b].copy()
    if E is not None:
        Q, o = E[:3, :3], E[:3, 3]
        c, I = Q.T @ (c - o), Q.T @ I @ Q
    return Inertial(float(m.body_mass[b]), c, 0.5 * (I + I.T))


def _site_pose(m: mujoco.MjModel, s: int) -> np.ndarray:
    return make_transform(quat_to_mat(m.site_quat[s]), m.site_pos[s])


def _free_body(m: mujoco.MjModel, name: str, what: str, where: str) -> int:
    b = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, name)
    if b < 0:
        raise ModelError(f"{where}: no body named {name!r} ({what}; the convention: README 'Bring your own robot')")
    if m.body_parentid[b] != 0:
        raise ModelError(f"{where}: body {name!r} must be a child of the world body ({what})")
    if m.body_jntnum[b] != 1 or m.jnt_type[m.body_jntadr[b]] != mujoco.mjtJoint.mjJNT_FREE:
        raise ModelError(f"{where}: body {name!r} must have exactly one joint, a free joint ({what})")
    return b


def robot_from_model(m: mujoco.MjModel, source: str = "<model>") -> RobotDescription:
    """The RobotDescription of a compiled MuJoCo model that follows the convention (module docstring)."""
    O = mujoco.mjtObj
    where = Path(source).name if source != "<model>" else source
    if np.any(m.opt.gravity != 0.0):
        raise ModelError(
            f"{where}: gravity is {m.opt.gravity.tolist()}; a free-floating robot needs "
            '<option gravity="0 0 0"/> (the analytical model conserves momentum)'
        )
    base = _free_body(m, "base", "the free-floating base", where)
    target = _free_body(m, "target", "the held target", where)
    ee_sites = [(s, _name(m, O.mjOBJ_SITE, s)) for s in range(m.nsite) if _name(m, O.mjOBJ_SITE, s).endswith("/ee")]
    if not ee_sites:
        raise ModelError(f"{where}: no end-effector site: the last body of each arm needs a site named '<arm>/ee'")
    on_chain: dict[int, str] = {}
    arms = []
    for s, sname in ee_sites:
        arm = sname[: -len("/ee")]
        chain = []
        b = int(m.site_bodyid[s])
        while b not in (base, 0):
            chain.append(b)
            b = int(m.body_parentid[b])
        if b != base or not chain:
            raise ModelError(f"{where}: site {sname!r} is not on a chain of bodies below 'base' (arm {arm!r})")
        chain.reverse()
        for b in chain:
            bname = _name(m, O.mjOBJ_BODY, b)
            if b in on_chain:
                raise ModelError(
                    f"{where}: body {bname!r} is on the chains of arms {on_chain[b]!r} and {arm!r}; "
                    "the arms must be separate serial chains from the base"
                )
            on_chain[b] = arm
            if m.body_jntnum[b] != 1 or m.jnt_type[m.body_jntadr[b]] != mujoco.mjtJoint.mjJNT_HINGE:
                raise ModelError(
                    f"{where}: body {bname!r} on arm {arm!r} must have exactly one hinge joint "
                    f"(it has {m.body_jntnum[b]} joints)"
                )
        arms.append((arm, s, chain))
    for b in range(1, m.nbody):
        if b not in (base, target) and b not in on_chain:
            raise ModelError(
                f"{where}: body {_name(m, O.mjOBJ_BODY, b)!r} is neither the base, the target nor on "
                "an arm's chain ending in a site '<arm>/ee'; its mass would be missing from the model"
            )
    arms.sort(key=lambda a: int(m.body_jntadr[a[2][0]]))  # joint vector order: the file's joint order
    return RobotDescription(
        name=Path(source).stem,
        base=BodyDescription("base", _body_inertial(m, base), collision=_collision(m, base)),
        arms=tuple(_arm(m, arm, s, chain, target, where) for arm, s, chain in arms),
        target=BodyDescription("target", _body_inertial(m, target), collision=_collision(m, target)),
        source=source,
    )


def _actuator(m: mujoco.MjModel, j: int, jname: str, where: str) -> str:
    O = mujoco.mjtObj
    acts = [
        a for a in range(m.nu) if m.actuator_trntype[a] == mujoco.mjtTrn.mjTRN_JOINT and m.actuator_trnid[a, 0] == j
    ]
    if len(acts) != 1:
        raise ModelError(f"{where}: joint {jname!r} needs exactly one joint-rate actuator, found {len(acts)}")
    a = acts[0]
    name = _name(m, O.mjOBJ_ACTUATOR, a)
    kv = float(m.actuator_gainprm[a, 0])
    bias = m.actuator_biasprm[a]
    if not name:
        raise ModelError(f"{where}: the actuator of joint {jname!r} needs a name")
    if (
        m.actuator_biastype[a] != mujoco.mjtBias.mjBIAS_AFFINE
        or kv <= 0
        or bias[0] != 0
        or bias[1] != 0
        or bias[2] != -kv
    ):
        raise ModelError(
            f"{where}: actuator {name!r} of joint {jname!r} is not a joint-rate servo "
            '(valid: <velocity kv=...> or <general gainprm="kv" biastype="affine" biasprm="0 0 -kv">)'
        )
    return name


COLLISION_GROUP = 3  # a user MJCF's collision geoms: its sphere, capsule and box geoms in this group
_KINDS = {int(mujoco.mjtGeom.mjGEOM_SPHERE): ("sphere", 1), int(mujoco.mjtGeom.mjGEOM_CAPSULE): ("capsule", 2)}
_KINDS[int(mujoco.mjtGeom.mjGEOM_BOX)] = ("box", 3)


def _collision(m: mujoco.MjModel, b: int) -> tuple[CollisionShape, ...]:
    """Body b's collision shapes: its sphere, capsule and box geoms in COLLISION_GROUP, in its frame."""
    out = []
    for g in range(m.ngeom):
        kind = _KINDS.get(int(m.geom_type[g]))
        if int(m.geom_bodyid[g]) == b and int(m.geom_group[g]) == COLLISION_GROUP and kind is not None:
            size = tuple(float(x) for x in m.geom_size[g][: kind[1]])
            pos, quat = m.geom_pos[g], m.geom_quat[g]
            out.append(CollisionShape(kind[0], size, (pos[0], pos[1], pos[2]), (quat[0], quat[1], quat[2], quat[3])))
    return tuple(out)


def _arm(m: mujoco.MjModel, arm: str, ee_site: int, chain: list[int], target: int, where: str) -> ArmDescription:
    O = mujoco.mjtObj
    grasp = mujoco.mj_name2id(m, O.mjOBJ_SITE, f"target/grasp_{arm}")
    if grasp < 0 or m.site_bodyid[grasp] != target:
        raise ModelError(f"{where}: no site 'target/grasp_{arm}' on body 'target' (the grasp frame of arm {arm!r})")
    welds = [
        e
        for e in range(m.neq)
        if m.eq_type[e] == mujoco.mjtEq.mjEQ_WELD
        and m.eq_objtype[e] == O.mjOBJ_SITE
        and {int(m.eq_obj1id[e]), int(m.eq_obj2id[e])} == {ee_site, grasp}
    ]
    if len(welds) != 1:
        raise ModelError(
            f"{where}: arm {arm!r} needs one weld between sites '{arm}/ee' and 'target/grasp_{arm}' "
            f'(found {len(welds)}: <weld site1="{arm}/ee" site2="target/grasp_{arm}"/>)'
        )
    joints = []
    E_prev = np.eye(4)  # the base frame is the base body frame
    for b in chain:
        j = int(m.body_jntadr[b])
        jname = _name(m, O.mjOBJ_JOINT, j)
        if not jname:
            raise ModelError(f"{where}: the joint of body {_name(m, O.mjOBJ_BODY, b)!r} needs a name")
        E = _axis_frame(m.jnt_axis[j], m.jnt_pos[j])  # joint frame in the body frame
        T0 = make_transform(quat_to_mat(m.body_quat[b]), m.body_pos[b])  # body in its parent at qpos = ref
        C = invert_transform(E_prev) @ T0 @ E
        identity = np.array_equal(E, np.eye(4))
        joints.append(
            Joint(
                name=jname,
                rotation=C[:3, :3].copy(),
                translation=C[:3, 3].copy(),
                d=0.0,
                offset=-float(m.qpos0[m.jnt_qposadr[j]]),
                link=_body_inertial(m, b, None if identity else E),
                body=_name(m, O.mjOBJ_BODY, b),
                actuator=_actuator(m, j, jname, where),
                body_pose=None if identity else invert_transform(E),
                armature=float(m.dof_armature[m.jnt_dofadr[j]]),
                range=_joint_range(m, j),
                collision=_collision(m, b),
            )
        )
        E_prev = E
    tool = invert_transform(E_prev) @ _site_pose(m, ee_site)
    return ArmDescription(
        name=arm,
        joints=tuple(joints),
        grasp=_site_pose(m, grasp),
        tool=None if np.array_equal(tool, np.eye(4)) else tool,
    )


def load_robot(name: str = "paper", mjcf: str | Path | None = None) -> tuple[RobotDescription, Path]:
    """(description, MJCF path the plant loads): a packaged robot by name with its generated scene,
    or, when `mjcf` is given, the robot of that file: a packaged robot's data when the file is (a
    copy of) its generated MJCF, else the robot read from the file (mjcf_reader; ModelError if it
    breaks the convention)."""
    if mjcf is None:
        return packaged_robot(name), robot_dir(name) / SCENE_FILE
    path = Path(mjcf)
    if path.name in (ROBOT_FILE, SCENE_FILE) and (path.parent / ROBOT_FILE).is_file():
        text = (path.parent / ROBOT_FILE).read_bytes()
        for packaged in ROBOT_NAMES:  # the generated file itself: its data, not a re-reading of the file
            if text == (robot_dir(packaged) / ROBOT_FILE).read_bytes():
                return packaged_robot(packaged), path
    return read_robot(path), path
