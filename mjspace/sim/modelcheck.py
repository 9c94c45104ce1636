"""One robot per run: the MJCF the plant loads held against the analytical model.

:func:`compare_plant` lists every quantity in which the MuJoCo model and the robot data
(the run's :class:`~mjspace.robot.schema.RobotDescription`, which the controllers and the
judge use) disagree beyond round-off: zero gravity; every body's mass, centre of mass and
inertia (base, links, target); every joint's type, anchor and axis; the link
frames (the joint frames times the description's body_pose); the end-effector
sites; the grasp sites on the target; the welds (site to site, end effector k to grasp
site k, active); and the total mass (an extra body shows there). Positions, axes and
inertias are compared in the inertial frame at a few configurations, so the result does
not depend on how either side lays out its local frames. The drives' armature is not
compared: it adds to the joint-space inertia only, and the recorded-command test replays
the controller on a plant without it (tests/control/test_recorded_commands.py).

Every run calls :func:`check_plant` before its first step (a mismatch is a ModelError:
exit 2, naming the quantity, both values and the body; a model and robot that passed in this
process pass again unchecked); ``mjspace model`` prints the same list. The full agreement
study lives in tests/model/test_model_vs_mujoco.py.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np

from ..errors import ModelError
from ..model.kinematics import ChainModel
from ..model.lie import quat_to_mat
from ..model.momentum import MomentumModel
from ..robot.schema import BodyDescription, RobotDescription
from .mjcf_reader import load_robot
from .plant import DEFAULT_MODEL, Plant

__all__ = ["Mismatch", "compare_plant", "check_plant", "model_report", "ROUND_OFF"]

ROUND_OFF = 1e-9  # relative (absolute [m] for positions, [-] for axes and rotations)
FK_TOL = 1e-12  # [m], entries of rotation matrices
MOMENTUM_TOL = 1e-9  # relative


@dataclass
class Mismatch:
    quantity: str
    body: str
    mjcf: object
    model: object
    where: str = ""  # the configuration, when the quantity depends on it

    def __str__(self) -> str:
        at = f" ({self.where})" if self.where else ""
        return f"{self.quantity} of {self.body!r}: MJCF {_show(self.mjcf)}, analytical model {_show(self.model)}{at}"


def _show(x) -> str:
    a = np.asarray(x, dtype=float)
    if a.ndim == 0:
        return f"{float(a):.9g}"
    return np.array2string(a, precision=6, suppress_small=True, separator=", ").replace("\n", "")


def _differs(a, b, relative: bool) -> bool:
    a, b = np.asarray(a, float), np.asarray(b, float)
    scale = max(float(np.abs(b).max()), 1.0) if relative else 1.0
    return not np.all(np.isfinite(a)) or float(np.abs(a - b).max()) > ROUND_OFF * scale


def _states(chain: ChainModel, n: int, seed: int):
    """Configurations: all zero at the origin, then random base poses and joint angles."""
    yield np.zeros(3), np.array([1.0, 0, 0, 0]), np.zeros(chain.n), np.array([2.5, 0, 0]), np.array([1.0, 0, 0, 0])
    rng = np.random.default_rng(seed)
    for _ in range(n - 1):
        qb, qt = rng.normal(size=4), rng.normal(size=4)
        yield (
            rng.normal(size=3),
            qb / np.linalg.norm(qb),
            rng.uniform(-np.pi, np.pi, chain.n),
            rng.normal(size=3),
            qt / np.linalg.norm(qt),
        )


def _world_inertia(m: mujoco.MjModel, d: mujoco.MjData, b: int) -> np.ndarray:
    R = d.ximat[b].reshape(3, 3)
    return R @ np.diag(m.body_inertia[b]) @ R.T


def _grasps_and_welds(plant: Plant, robot: RobotDescription, note, name) -> None:
    """The grasp sites in the target frame and the welds (site to site, end effector k to grasp site k)."""
    m, S = plant.model, mujoco.mjtObj.mjOBJ_SITE
    for k, arm in enumerate(robot.arms):
        s = plant.grasp_sites[k]
        note("body of the grasp site", name(S, s), m.site_bodyid[s], plant.target_body, relative=False)
        note("grasp site position in the target frame [m]", name(S, s), m.site_pos[s], arm.grasp[:3, 3], False)
        note(
            "grasp site rotation in the target frame", name(S, s), quat_to_mat(m.site_quat[s]), arm.grasp[:3, :3], False
        )
        e = plant.welds[k]
        sites = sorted((int(m.eq_obj1id[e]), int(m.eq_obj2id[e])))  # either order welds the same
        weld = (int(m.eq_type[e]), int(m.eq_objtype[e]), *sites, int(m.eq_active0[e]))
        want = (int(mujoco.mjtEq.mjEQ_WELD), int(S), *sorted((plant.ee_sites[k], s)), 1)
        note(
            "weld (type, object type, sites (by id), active)",
            name(mujoco.mjtObj.mjOBJ_EQUALITY, e),
            weld,
            want,
            relative=False,
        )


def _free_body(note, name: str, m: mujoco.MjModel, d: mujoco.MjData, b: int, spec: BodyDescription, R, p, where):
    """The base's or the target's centre of mass and inertia, inertial frame, at body pose (R, p)."""
    note("centre of mass [m]", name, d.xipos[b], p + R @ spec.inertial.com, relative=False, where=where)
    I = R @ spec.inertial.inertia @ R.T
    note("inertia [kg m^2] (inertial frame)", name, _world_inertia(m, d, b), I, relative=True, where=where)


def compare_plant(
    plant: Plant, robot: RobotDescription | None = None, n_states: int = 3, seed: int = 0
) -> list[Mismatch]:
    """Every quantity in which the plant's MJCF and `robot` (default: the plant's) disagree beyond
    round-off (the first found of each)."""
    robot = plant.robot if robot is None else robot
    chain = ChainModel(robot)
    m, d = plant.model, plant.data
    out: dict[tuple[str, str], Mismatch] = {}

    def note(quantity: str, body: str, mj, model, relative: bool, where: str = "") -> None:
        if (quantity, body) not in out and _differs(mj, model, relative):
            out[(quantity, body)] = Mismatch(quantity, body, mj, model, where)

    name = lambda kind, i: mujoco.mj_id2name(m, kind, int(i)) or f"#{i}"  # noqa: E731
    B, J, S = mujoco.mjtObj.mjOBJ_BODY, mujoco.mjtObj.mjOBJ_JOINT, mujoco.mjtObj.mjOBJ_SITE
    note("gravity [m/s^2]", "world", m.opt.gravity, np.zeros(3), relative=False)
    note("total mass [kg]", "world", plant.total_mass, robot.total_mass, relative=True)
    # bodies of the analytical model: base, each arm's links (the bodies of its joints), target
    joints = [j for a in robot.arms for j in a.joints]
    jids = [mujoco.mj_name2id(m, J, j.name) for j in joints]
    jbody = [int(m.jnt_bodyid[jid]) for jid in jids]
    for b, spec in ((plant.base_body, robot.base), (plant.target_body, robot.target)):
        note("mass [kg]", name(B, b), m.body_mass[b], spec.mass, relative=True)
    for b, jid, joint in zip(jbody, jids, joints):
        note("mass [kg]", name(B, b), m.body_mass[b], joint.link.mass, relative=True)
        note("joint type (3 = hinge)", name(B, b), m.jnt_type[jid], int(mujoco.mjtJoint.mjJNT_HINGE), False)
    _grasps_and_welds(plant, robot, note, name)
    for c, (pb, qb, th, pt, qt) in enumerate(_states(chain, n_states, seed)):
        where = "all joints at 0, base at the origin" if c == 0 else f"random configuration {c} (seed {seed})"
        plant.reset(th, pt, qt, base_pos=pb, base_quat=qb)
        kin = chain.fk1(pb, quat_to_mat(qb), th)
        _free_body(note, name(B, plant.base_body), m, d, plant.base_body, robot.base, quat_to_mat(qb), pb, where)
        _free_body(note, name(B, plant.target_body), m, d, plant.target_body, robot.target, quat_to_mat(qt), pt, where)
        for j, (b, jid, joint) in enumerate(zip(jbody, jids, joints)):
            Rj, pj = kin.joint_R[0, j], kin.joint_p[0, j]
            Rb, pbody = Rj, pj  # the MuJoCo body frame: the joint frame, or the joint frame x body_pose
            if joint.body_pose is not None:
                Rb, pbody = Rj @ joint.body_pose[:3, :3], pj + Rj @ joint.body_pose[:3, 3]
            note("link frame origin [m]", name(B, b), d.xpos[b], pbody, relative=False, where=where)
            note("link frame rotation", name(B, b), d.xmat[b].reshape(3, 3), Rb, relative=False, where=where)
            note("joint axis", name(J, jid), d.xaxis[jid], Rj[:, 2], relative=False, where=where)
            note("joint anchor [m]", name(J, jid), d.xanchor[jid], pj, relative=False, where=where)
            com = pj + Rj @ joint.link.com
            note("centre of mass [m]", name(B, b), d.xipos[b], com, relative=False, where=where)
            I = Rj @ joint.link.inertia @ Rj.T
            note(
                "inertia [kg m^2] (inertial frame)", name(B, b), _world_inertia(m, d, b), I, relative=True, where=where
            )
        for k, s in enumerate(plant.ee_sites):
            note("end-effector site position [m]", name(S, s), d.site_xpos[s], kin.ee_p[0, k], False, where)
            note("end-effector site rotation", name(S, s), d.site_xmat[s].reshape(3, 3), kin.ee_R[0, k], False, where)
    return list(out.values())


# (the plant's model key, the robot's fingerprint) of every plant check_plant found equal: the check
# reads only the compiled model and the description, so an equal pair passes again (13 ms a run)
_PASSED: set[tuple[bytes, str]] = set()


def check_plant(plant: Plant, robot: RobotDescription | None = None) -> None:
    """ModelError naming every disagreement between the plant's MJCF and the analytical model
    (a model and robot that passed before in this process pass again unchecked; the check's
    states are left in the plant's data only when it runs)."""
    seen = (plant.model_key, (plant.robot if robot is None else robot).fingerprint())
    if seen in _PASSED:
        return
    bad = compare_plant(plant, robot)
    if bad:
        lines = "; ".join(str(x) for x in bad[:6]) + (f"; and {len(bad) - 6} more" if len(bad) > 6 else "")
        raise ModelError(
            f"{plant.model_path}: the MJCF disagrees with the analytical model the controller and the "
            f"validation use (one robot per run): {lines}. Edit mjspace/robot/description.py and regenerate with "
            "`mjspace model --write`, or fix the MJCF, or name the file as the scenario's robot ([robot] mjcf); "
            "`mjspace model --model FILE` lists every difference."
        )
    _PASSED.add(seen)


def model_report(
    model_path: Path | None = None, n_states: int = 20, seed: int = 0, robot: RobotDescription | None = None
) -> tuple[str, bool]:
    """`mjspace model`: the MJCF at `model_path` held against `robot`'s analytical model (default: the
    paper's; mjcf_reader.load_robot gives the others): the structural comparison above, then FK and
    momentum at n_states random states; the report text and whether every check passed."""
    if robot is None:
        robot, own = load_robot("paper")
        model_path = model_path or own
    plant = Plant(robot, model_path or DEFAULT_MODEL)
    mismatches = compare_plant(plant, robot)
    chain = ChainModel(robot)
    mom = MomentumModel(chain, include_target=False)
    m, d = plant.model, plant.data
    rng = np.random.default_rng(seed)
    fk_err, mom_err = 0.0, 0.0
    for _ in range(n_states):
        q = rng.normal(size=4)
        q /= np.linalg.norm(q)
        pb, th = rng.normal(size=3), rng.uniform(-np.pi, np.pi, chain.n)
        plant.reset(th, np.array([5.0, 0, 0]), base_pos=pb, base_quat=q)
        d.qvel[plant.base_dof : plant.base_dof + 6] = rng.normal(size=6)
        d.qvel[plant.joint_dof] = rng.normal(size=chain.n)
        d.qvel[plant.target_dof : plant.target_dof + 6] = 0.0
        mujoco.mj_forward(m, d)
        st = plant.state()
        kin = chain.fk1(pb, quat_to_mat(q), th)
        for k, sid in enumerate(plant.ee_sites):
            fk_err = max(
                fk_err,
                np.abs(d.site_xpos[sid] - kin.ee_p[0, k]).max(),
                np.abs(d.site_xmat[sid].reshape(3, 3) - kin.ee_R[0, k]).max(),
            )
        # Robot without the (resting) target: compare with MuJoCo's base subtree about its COM.
        mujoco.mj_subtreeVel(m, d)
        b = plant.base_body
        h_mj = np.concatenate([m.body_subtreemass[b] * d.subtree_linvel[b], d.subtree_angmom[b]])
        mm = mom.matrices(kin, point=d.subtree_com[b][None])
        h = mm.H_b[0] @ st.base_twist + mm.H_m[0] @ st.thetadot
        mom_err = max(mom_err, float(np.linalg.norm(h - h_mj) / np.linalg.norm(h_mj)))
    ok = fk_err <= FK_TOL and mom_err <= MOMENTUM_TOL and not mismatches
    lines = [
        f"model: {plant.model_path} (sha256 {plant.model_hash})",
        f"bodies {m.nbody}, joints {m.njnt}, dofs {m.nv}, actuators {m.nu}, welds {m.neq}; "
        f"timestep {m.opt.timestep} s, integrator {mujoco.mjtIntegrator(m.opt.integrator).name}",
        f"total mass {plant.total_mass:.6g} kg (analytical model: {robot.total_mass:.6g} kg)",
        "masses, inertias, centres of mass, joint axes, link frames, end-effector and grasp sites, target, welds, "
        f"gravity: {len(mismatches)} mismatch(es) beyond round-off ({ROUND_OFF:g})",
        *(f"  MISMATCH {x}" for x in mismatches),
        f"{n_states} random states: end-effector poses max error {fk_err:.2e} (budget {FK_TOL:g}); "
        f"momentum relative error {mom_err:.2e} (budget {MOMENTUM_TOL:g})",
        f"verdict: {'agree' if ok else 'DISAGREE'}",
    ]
    return "\n".join(lines), ok
