"""Shared helpers for the tests that hold the analytical model against MuJoCo.

The MuJoCo side of every helper uses MuJoCo alone (its own site poses, its own site
Jacobians, its own grasp-site placement in the target body), so that a comparison with the
analytical model in mjspace is a comparison of two independent computations.

Conventions at the MuJoCo edge: qpos of a free joint is [pos (3), quat wxyz
(4)]; qvel of a free joint is [linear velocity of the body origin in the WORLD frame (3),
angular velocity in the BODY frame (3)]. The analytical model uses inertial-frame angular
velocities throughout, so w_body = R^T w_world at the edge.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass
from functools import cache
from pathlib import Path

import mujoco
import numpy as np

ROOT = Path(__file__).resolve().parents[2]
if str(ROOT) not in sys.path:  # in case mjspace is not installed: import it from this checkout
    sys.path.insert(0, str(ROOT))

from mjspace.model.kinematics import ChainModel  # noqa: E402
from mjspace.model.lie import quat_to_mat, so3_exp, so3_log  # noqa: E402
from mjspace.model.momentum import MomentumModel  # noqa: E402
from mjspace.robot import RobotDescription, packaged_robot, paper_robot  # noqa: E402

ROBOT_XML = ROOT / "mjspace" / "robot" / "mjcf" / "space_robot.xml"
SCENE_XML = ROOT / "mjspace" / "robot" / "mjcf" / "scene.xml"

ARMS = ("left", "right")
N_STATES = 24  # random states per check (the brief asks for 20+)
CASES = ("paper", "three_arm", "single_arm", "user")  # robots the model-vs-MuJoCo checks run on


@dataclass
class Case:
    """One robot the model is checked on: its description and the MJCF MuJoCo loads."""

    name: str
    robot: RobotDescription
    xml: Path

    def __post_init__(self):
        self.chain = ChainModel(self.robot)
        self.momentum = MomentumModel(self.chain, include_target=True)

    def fk1(self, s: "State"):
        return self.chain.fk1(s.base_p, s.base_R, s.theta)

    def random_states(self, seed: int, n: int = N_STATES) -> list["State"]:
        rng = np.random.default_rng(seed)
        return [random_state(rng, self.robot.n_joints) for _ in range(n)]

    def link_poses(self, kin) -> tuple[np.ndarray, np.ndarray]:
        """Model poses (n, 3), (n, 3, 3) of the MuJoCo link bodies: joint frame x body_pose."""
        joints = [j for a in self.robot.arms for j in a.joints]
        p, R = kin.joint_p[0].copy(), kin.joint_R[0].copy()
        for i, j in enumerate(joints):
            if j.body_pose is not None:
                p[i] = p[i] + R[i] @ j.body_pose[:3, 3]
                R[i] = R[i] @ j.body_pose[:3, :3]
        return p, R


_USER_XML: dict = {}


def make_case(name: str, tmp_dir: Path | None = None) -> Case:
    """A Case by name: a packaged robot with its generated MJCF, or 'user' (tests/user_robot.py)."""
    if name == "user":
        from mjspace.sim.mjcf_reader import read_robot
        from user_robot import write_user_robot

        if "path" not in _USER_XML:
            _USER_XML["path"] = write_user_robot(tmp_dir)
        return Case(name, read_robot(_USER_XML["path"]), _USER_XML["path"])
    from mjspace.sim.mjcf import robot_dir

    return Case(name, packaged_robot(name), robot_dir(name) / "space_robot.xml")


@cache
def robot():
    return paper_robot()


@cache
def chain() -> ChainModel:
    return ChainModel(robot())


@cache
def momentum_model() -> MomentumModel:
    return MomentumModel(chain(), include_target=True)


def load_model(path: Path = ROBOT_XML) -> mujoco.MjModel:
    return mujoco.MjModel.from_xml_path(str(path))


@dataclass(frozen=True)
class Layout:
    """Where things sit in a MuJoCo model, looked up by name (never by assumed order)."""

    base_qpos: int
    base_dof: int
    target_qpos: int
    target_dof: int
    joint_qpos: np.ndarray  # (n,) the arms' joints in the description's order
    joint_dof: np.ndarray  # (n,)
    ee_site: tuple[int, ...]  # <arm>/ee per arm
    grasp_site: tuple[int, ...]  # target/grasp_<arm> per arm
    link_body: np.ndarray  # (n,) the link body of every joint
    base_body: int
    target_body: int


def layout(m: mujoco.MjModel, rob: RobotDescription | None = None) -> Layout:
    def jid(name):
        i = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, name)
        assert i >= 0, f"joint {name!r} missing from the model"
        return i

    def sid(name):
        i = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, name)
        assert i >= 0, f"site {name!r} missing from the model"
        return i

    def bid(name):
        i = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, name)
        assert i >= 0, f"body {name!r} missing from the model"
        return i

    rob = rob or robot()
    if rob.name == "paper":
        assert rob.joint_names() == [f"{a}/joint{j}" for a in ARMS for j in range(1, 8)]
    jn = rob.joint_names()
    arms = [a.name for a in rob.arms]
    jb, jt = jid("base"), jid("target")
    return Layout(
        base_qpos=int(m.jnt_qposadr[jb]),
        base_dof=int(m.jnt_dofadr[jb]),
        target_qpos=int(m.jnt_qposadr[jt]),
        target_dof=int(m.jnt_dofadr[jt]),
        joint_qpos=np.array([m.jnt_qposadr[jid(n)] for n in jn]),
        joint_dof=np.array([m.jnt_dofadr[jid(n)] for n in jn]),
        ee_site=tuple(sid(f"{a}/ee") for a in arms),
        grasp_site=tuple(sid(f"target/grasp_{a}") for a in arms),
        link_body=np.array([bid(j.body) for a in rob.arms for j in a.joints]),
        base_body=bid("base"),
        target_body=bid("target"),
    )


# ---------------------------------------------------------------------- random states
def random_unit_quat(rng: np.random.Generator) -> np.ndarray:
    """Uniform on SO(3): a normalised 4-D Gaussian, scalar first, w >= 0."""
    q = rng.normal(size=4)
    q /= np.linalg.norm(q)
    return q if q[0] >= 0 else -q


def random_rotation(rng: np.random.Generator) -> np.ndarray:
    return quat_to_mat(random_unit_quat(rng))


@dataclass
class State:
    base_p: np.ndarray  # (3,) [m]
    base_q: np.ndarray  # (4,) wxyz
    theta: np.ndarray  # (n,) [rad]
    xdot_b: np.ndarray  # (6,) [v_b; w_b], w_b inertial [m/s, rad/s]
    thetadot: np.ndarray  # (n,) [rad/s]

    @property
    def base_R(self) -> np.ndarray:
        return quat_to_mat(self.base_q)


def random_state(rng: np.random.Generator, n: int = 14) -> State:
    return State(
        base_p=rng.uniform(-3.0, 3.0, size=3),
        base_q=random_unit_quat(rng),
        theta=rng.uniform(-np.pi, np.pi, size=n),
        xdot_b=rng.normal(scale=0.5, size=6),
        thetadot=rng.normal(scale=0.5, size=n),
    )


def random_states(seed: int, n: int = N_STATES) -> list[State]:
    rng = np.random.default_rng(seed)
    return [random_state(rng) for _ in range(n)]


def fk1(s: State):
    return chain().fk1(s.base_p, s.base_R, s.theta)


# ---------------------------------------------------------------------- MuJoCo state
def site_local_pose(m: mujoco.MjModel, site: int) -> np.ndarray:
    """4x4 pose of a site in its parent body, as MuJoCo compiled it."""
    R = np.empty(9)
    mujoco.mju_quat2Mat(R, m.site_quat[site])
    T = np.eye(4)
    T[:3, :3] = R.reshape(3, 3)
    T[:3, 3] = m.site_pos[site]
    return T


def mat2quat(R: np.ndarray) -> np.ndarray:
    q = np.empty(4)
    mujoco.mju_mat2Quat(q, np.ascontiguousarray(R).reshape(9))
    return q


def set_state(m: mujoco.MjModel, d: mujoco.MjData, s: State, lay: Layout | None = None,
              target_rigid: bool = True, xdot_b: np.ndarray | None = None) -> None:
    """Write base, joints, and (if target_rigid) a target moving rigidly with the FIRST end effector.

    Everything about the target is computed by MuJoCo: the left EE pose (site_xpos/xmat),
    its twist (mj_jacSite times qvel), and the grasp site's pose in the target body. Ends
    with mj_forward and mj_subtreeVel.
    """
    lay = lay or layout(m)
    xb = s.xdot_b if xdot_b is None else xdot_b
    R_b = s.base_R
    d.qpos[:] = 0.0
    d.qvel[:] = 0.0
    d.qpos[lay.base_qpos : lay.base_qpos + 3] = s.base_p
    d.qpos[lay.base_qpos + 3 : lay.base_qpos + 7] = s.base_q
    d.qpos[lay.joint_qpos] = s.theta
    d.qpos[lay.target_qpos + 3] = 1.0
    d.qvel[lay.base_dof : lay.base_dof + 3] = xb[:3]
    d.qvel[lay.base_dof + 3 : lay.base_dof + 6] = R_b.T @ xb[3:]  # angular velocity in the BODY frame
    d.qvel[lay.joint_dof] = s.thetadot
    mujoco.mj_forward(m, d)
    if target_rigid:
        se, sg = lay.ee_site[0], lay.grasp_site[0]
        T_e = np.eye(4)
        T_e[:3, :3] = d.site_xmat[se].reshape(3, 3)
        T_e[:3, 3] = d.site_xpos[se]
        T_t = T_e @ np.linalg.inv(site_local_pose(m, sg))  # T_t = T_e tTe^-1
        jacp = np.zeros((3, m.nv))
        jacr = np.zeros((3, m.nv))
        mujoco.mj_jacSite(m, d, jacp, jacr, se)
        v_e, w_e = jacp @ d.qvel, jacr @ d.qvel  # target qvel is still zero here
        p_t, R_t = T_t[:3, 3], T_t[:3, :3]
        v_t = v_e + np.cross(w_e, p_t - T_e[:3, 3])
        d.qpos[lay.target_qpos : lay.target_qpos + 3] = p_t
        d.qpos[lay.target_qpos + 3 : lay.target_qpos + 7] = mat2quat(R_t)
        d.qvel[lay.target_dof : lay.target_dof + 3] = v_t
        d.qvel[lay.target_dof + 3 : lay.target_dof + 6] = R_t.T @ w_e
        mujoco.mj_forward(m, d)
    mujoco.mj_subtreeVel(m, d)


def mujoco_momentum(m: mujoco.MjModel, d: mujoco.MjData) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(P, L about the system's centre of mass, that centre of mass), from MuJoCo.

    MuJoCo docs (XMLreference.rst, subtreelinvel/subtreeangmom): subtree_linvel is the
    linear velocity of the subtree's centre of mass, subtree_angmom the angular momentum
    about the subtree's centre of mass, both in global coordinates. Body 0 (world) roots
    the whole system. mj_subtreeVel must have run (set_state does it).
    """
    P = m.body_subtreemass[0] * d.subtree_linvel[0].copy()
    return P, d.subtree_angmom[0].copy(), d.subtree_com[0].copy()


# ---------------------------------------------------------------------- finite differences
def twist_step(s: State, h: float, xdot_b: np.ndarray, thetadot: np.ndarray):
    """Configuration after moving for time h along base twist xdot_b (inertial) and joint rates."""
    p = s.base_p + h * xdot_b[:3]
    R = so3_exp(h * xdot_b[3:]) @ s.base_R
    th = s.theta + h * thetadot
    return p, R, th


def frame_velocity_fd(pose_at, h: float):
    """Central-difference linear and (inertial) angular velocity of frames pose_at(t) -> (p (...,3), R (...,3,3))."""
    pp, Rp = pose_at(+h)
    pm, Rm = pose_at(-h)
    v = (pp - pm) / (2 * h)
    Rrel = Rp @ np.swapaxes(Rm, -1, -2)
    flat = Rrel.reshape(-1, 3, 3)
    w = np.stack([so3_log(r) for r in flat]).reshape(Rrel.shape[:-2] + (3,)) / (2 * h)
    return v, w
