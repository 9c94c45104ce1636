"""The analytical model (mjspace.model.kinematics, mjspace.model.momentum) held against MuJoCo.

MuJoCo is the plant; the numpy model is what the controller believes. Every check below
puts both in the same random state (random base position, random unit quaternion, joints
uniform in [-pi, pi], random rates and base twist; seeded) and compares.

Frame conventions at the edge (derived in each test): MuJoCo's free-joint
qvel is [v (world), w (BODY)]; the model's base twist is [v_b; w_b] with w_b inertial, so
w_world = R_b w_body and a MuJoCo Jacobian column block for the base rotation equals the
model's block times R_b.

Every check runs on four robots (helpers_model.CASES): the paper's, the packaged three-arm
and single-arm robots, and a user's MJCF written by tests/user_robot.py (two different
6-DOF arms with non-DH offsets, read by mjspace.mjcf_reader). Every tolerance carries the
error measured on this machine (mujoco 4.0.1, numpy 2.x, 24 states, paper robot) and sits
about 100x above it; the other robots' measured figures are in the issue note (13).
"""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from helpers_model import (
    CASES,
    State,
    chain,
    frame_velocity_fd,
    layout,
    load_model,
    make_case,
    mujoco_momentum,
    set_state,
    site_local_pose,
    twist_step,
)
from user_robot import TARGET_POS
from mjspace.errors import QuaternionError, UnreachableError
from mjspace.model.ik import grasp_configuration
from mjspace.model.lie import check_unit_quat, so3_log
from mjspace.model.momentum import base_twist_from_joint_rates, generalized_jacobian

POSE_TOL = 1e-12  # [m] and [-]; measured max 5.8e-15 (positions), 3.9e-15 (rotation entries), 1.0e-14 (target)
JAC_TOL = 1e-12  # measured max 7.7e-15 (base rotation block), 6.7e-15 (joint block), 0 (base translation)
MOMENTUM_RTOL = 1e-12  # relative to |P| and to |L|; measured max 2.7e-15 (P), 3.9e-15 (L); 1.1e-14 on another seed
COM_TOL = 1e-12  # [m]; measured max 1.6e-15
FD_STEP = 1e-5  # [s] central-difference step along the motion; optimum of 1e-3..1e-6 (see below)
FD_RTOL = 1e-8  # relative to max |EE twist|; measured 1.5e-10 at h = 1e-5 (8.2e-9 at 1e-4, 9.3e-10 at 1e-6)
ZERO_MOMENTUM_RTOL = 1e-12  # |[P;L]| / |[P;L] of the joint motion alone|; measured max 7.9e-15 (MuJoCo), 4.0e-16 (model)


@pytest.fixture(scope="module", params=CASES)
def case(request, tmp_path_factory):
    return make_case(request.param, tmp_path_factory.mktemp("user_robot"))


@pytest.fixture(scope="module")
def mj(case):
    m = load_model(case.xml)
    return m, mujoco.MjData(m), layout(m, case.robot)


# ---------------------------------------------------------------------------- poses
def test_end_effector_and_link_poses_match_mujoco(mj, case):
    m, d, lay = mj
    err = dict(ee_p=0.0, ee_R=0.0, link_p=0.0, link_R=0.0, base=0.0)
    for s in case.random_states(seed=101):
        set_state(m, d, s, lay)
        kin = case.fk1(s)
        for k in range(case.robot.n_arms):
            err["ee_p"] = max(err["ee_p"], np.abs(kin.ee_p[0, k] - d.site_xpos[lay.ee_site[k]]).max())
            err["ee_R"] = max(err["ee_R"], np.abs(kin.ee_R[0, k] - d.site_xmat[lay.ee_site[k]].reshape(3, 3)).max())
        # the link body frames: the joint frames (generated MJCF) or the joint frames x body_pose (read MJCF)
        link_p, link_R = case.link_poses(kin)
        err["link_p"] = max(err["link_p"], np.abs(link_p - d.xpos[lay.link_body]).max())
        err["link_R"] = max(err["link_R"], np.abs(link_R - d.xmat[lay.link_body].reshape(-1, 3, 3)).max())
        err["base"] = max(
            err["base"],
            np.abs(d.xpos[lay.base_body] - s.base_p).max(),
            np.abs(d.xmat[lay.base_body].reshape(3, 3) - s.base_R).max(),
        )
    assert max(err.values()) <= POSE_TOL, err


def test_grasp_frames_and_implied_target_match_mujoco(mj, case):
    """The MJCF grasp sites are robot.py's tTe, and the model's target pose is MuJoCo's."""
    m, d, lay = mj
    for k, arm in enumerate(case.robot.arms):
        T = site_local_pose(m, lay.grasp_site[k])
        # measured 1.4e-15: the MJCF prints the site quaternion with 15 significant digits
        assert np.abs(T - arm.grasp).max() <= 1e-13, (arm.name, T, arm.grasp)
    err = 0.0
    for s in case.random_states(seed=102):
        set_state(m, d, s, lay)  # target placed by MuJoCo from its own left EE and grasp site
        kin = case.fk1(s)
        err = max(
            err,
            np.abs(kin.target_p[0] - d.xpos[lay.target_body]).max(),
            np.abs(kin.target_R[0] - d.xmat[lay.target_body].reshape(3, 3)).max(),
        )
    assert err <= POSE_TOL, err  # measured 1.0e-14


# ---------------------------------------------------------------------------- Jacobians
def test_jacobians_match_mj_jacSite(mj, case):
    """J_b, J_m against mj_jacSite, columns converted for MuJoCo's body-frame base rotation.

    MuJoCo: xdot_e = J_mj qvel with qvel_base = [v_b, w_body]. The model: xdot_e = J_b [v_b;
    w_world] + J_m thetadot with w_world = R_b w_body. So J_mj[:, base lin] = J_b[:, :3],
    J_mj[:, base rot] = J_b[:, 3:] R_b, J_mj[:, joint dofs] = J_m.
    """
    m, d, lay = mj
    jacp = np.zeros((3, m.nv))
    jacr = np.zeros((3, m.nv))
    bd = lay.base_dof
    err = np.zeros(3)
    for s in case.random_states(seed=103):
        set_state(m, d, s, lay)
        Jb, Jm = case.chain.jacobians(case.fk1(s))
        Jb, Jm = Jb[0], Jm[0]
        for k in range(case.robot.n_arms):
            mujoco.mj_jacSite(m, d, jacp, jacr, lay.ee_site[k])
            Jmj = np.vstack([jacp, jacr])
            rows = slice(6 * k, 6 * k + 6)
            err[0] = max(err[0], np.abs(Jmj[:, bd : bd + 3] - Jb[rows, :3]).max())
            err[1] = max(err[1], np.abs(Jmj[:, bd + 3 : bd + 6] - Jb[rows, 3:] @ s.base_R).max())
            err[2] = max(err[2], np.abs(Jmj[:, lay.joint_dof] - Jm[rows]).max())
            # the target's dofs do not move the end effectors
            assert not np.any(Jmj[:, lay.target_dof : lay.target_dof + 6])
    assert err.max() <= JAC_TOL, err


# ---------------------------------------------------------------------------- momentum
def test_total_momentum_matches_mujoco(mj, case):
    """[P; L] of base + 14 links + rigidly carried target, about the system centre of mass.

    MuJoCo's manual (XMLreference.rst, sensors subtreelinvel / subtreeangmom): subtree_linvel
    is the velocity of the subtree's centre of mass and subtree_angmom the angular momentum
    about the subtree's centre of mass, both global; body 0 roots the whole system.
    """
    m, d, lay = mj
    mom = case.momentum
    assert m.body_subtreemass[0] == pytest.approx(case.robot.total_mass, rel=1e-15)
    assert mom.total_mass == pytest.approx(case.robot.total_mass, rel=1e-15)
    errP = errL = errc = 0.0
    for s in case.random_states(seed=104):
        set_state(m, d, s, lay)
        P, L, com = mujoco_momentum(m, d)
        kin = case.fk1(s)
        c = mom.matrices(kin).com
        errc = max(errc, np.abs(c[0] - com).max())
        h = mom.momentum(kin, s.xdot_b[None], s.thetadot[None], point=c)[0]
        errP = max(errP, np.linalg.norm(h[:3] - P) / np.linalg.norm(P))
        errL = max(errL, np.linalg.norm(h[3:] - L) / np.linalg.norm(L))
    assert errc <= COM_TOL, errc
    assert errP <= MOMENTUM_RTOL, errP
    assert errL <= MOMENTUM_RTOL, errL


def test_momentum_without_target_differs_from_plant(mj, case):
    """include_target=False really leaves the 100 kg target out: the plant disagrees by O(1)."""
    from mjspace.model.momentum import MomentumModel

    m, d, lay = mj
    mom_no = MomentumModel(case.chain, include_target=False)
    worst = np.inf
    for s in case.random_states(seed=105, n=8):
        set_state(m, d, s, lay)
        P, _, _ = mujoco_momentum(m, d)
        h = mom_no.momentum(case.fk1(s), s.xdot_b[None], s.thetadot[None])[0]
        worst = min(worst, np.linalg.norm(h[:3] - P) / np.linalg.norm(P))
    assert worst > 1e-2, worst  # measured min 0.105: the target is 18% of the mass


# ---------------------------------------------------------------------------- generalized Jacobian
def test_generalized_jacobian_against_momentum_conserving_motion(case):
    """With zero momentum, J thetadot is the EE twist of the motion (base twist from Eq. 4).

    The motion: base along its predicted twist (r_b + h v_b, exp(h [w_b]x) R_b), joints along
    thetadot; the EE twist by central differences of FK. Step study (max relative error):
    h = 1e-3: 8.2e-7, 1e-4: 8.2e-9, 1e-5: 1.2e-10, 1e-6: 9.3e-10 (roundoff) -> h = 1e-5.
    """
    ch, mom = case.chain, case.momentum
    err = mom_err = 0.0
    for s in case.random_states(seed=106):
        kin = case.fk1(s)
        Jb, Jm = ch.jacobians(kin)
        mm = mom.matrices(kin)
        xb = base_twist_from_joint_rates(mm, s.thetadot[None])[0]
        J = generalized_jacobian(Jb, Jm, mm)[0]
        twist = J @ s.thetadot

        def pose(t, s=s, xb=xb):
            k = ch.fk1(*twist_step(s, t, xb, s.thetadot))
            return k.ee_p[0], k.ee_R[0]

        v, w = frame_velocity_fd(pose, FD_STEP)
        fd = np.concatenate([np.r_[v[i], w[i]] for i in range(case.robot.n_arms)])
        err = max(err, np.abs(fd - twist).max() / np.abs(twist).max())
        # and the predicted base twist really zeroes the model's momentum (about any point)
        h = mom.momentum(kin, xb[None], s.thetadot[None])[0]
        h0 = mom.momentum(kin, np.zeros((1, 6)), s.thetadot[None])[0]
        mom_err = max(mom_err, np.linalg.norm(h) / np.linalg.norm(h0))
    assert err <= FD_RTOL, err
    assert mom_err <= ZERO_MOMENTUM_RTOL, mom_err  # measured 4.0e-16


def test_predicted_base_twist_zeroes_mujoco_momentum(mj, case):
    """MuJoCo, given the joint rates and the model's base twist (w converted to the body frame),
    and the target rigid with the left EE, sees zero total momentum."""
    m, d, lay = mj
    mom = case.momentum
    err = 0.0
    for s in case.random_states(seed=107):
        mm = mom.matrices(case.fk1(s))
        xb = base_twist_from_joint_rates(mm, s.thetadot[None])[0]
        set_state(m, d, s, lay, xdot_b=xb)
        P, L, _ = mujoco_momentum(m, d)
        set_state(m, d, s, lay, xdot_b=np.zeros(6))  # the joint motion alone, base at rest
        P0, L0, _ = mujoco_momentum(m, d)
        err = max(err, np.linalg.norm(np.r_[P, L]) / np.linalg.norm(np.r_[P0, L0]))
    assert err <= ZERO_MOMENTUM_RTOL, err


# ---------------------------------------------------------------------------- the plant
def _weld_violation(m, d, lay) -> float:
    """Largest position [m] or rotation [rad] gap between an EE site and its grasp site."""
    worst = 0.0
    for se, sg in zip(lay.ee_site, lay.grasp_site):
        dp = np.linalg.norm(d.site_xpos[se] - d.site_xpos[sg])
        dr = np.linalg.norm(so3_log(d.site_xmat[se].reshape(3, 3) @ d.site_xmat[sg].reshape(3, 3).T))
        worst = max(worst, dp, dr)
    return worst


def test_scene_compiles(case):
    m = load_model(case.xml.parent / "scene.xml" if case.name != "user" else case.xml)
    n, N = case.robot.n_joints, case.robot.n_arms
    assert m.nq == 14 + n and m.nv == 12 + n and m.nu == n and m.neq == N


def test_keyframe_grasp_residual(mj, case):
    m, d, lay = mj
    mujoco.mj_resetDataKeyframe(m, d, mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_KEY, "grasp"))
    mujoco.mj_forward(m, d)
    assert np.allclose(d.qpos[lay.base_qpos : lay.base_qpos + 7], [0, 0, 0, 1, 0, 0, 0])
    target = TARGET_POS if case.name == "user" else (2.5, 0, 0)
    assert np.allclose(d.qpos[lay.target_qpos : lay.target_qpos + 7], [*target, 1, 0, 0, 0])
    res = _weld_violation(m, d, lay)
    assert res <= 1e-12, res  # measured 9.4e-15 (keyframe printed with 15 significant digits)


def test_steps_without_warnings_and_weld_holds(mj, case):
    """500 steps from the keyframe with small random (inconsistent) joint-rate commands.

    The commands fight the closed chain, so the weld stretches in proportion to them.
    Measured on the MJCF as of this writing (RK4, 0.5 ms, kv = I_j / 0.02 s), max over the run
    at |ctrl| <= 0.05 rad/s: 5.6e-5 (seed 108; seeds 1..3: 9.3e-5 .. 1.6e-4; it scales
    linearly with |ctrl|). Budget 1e-3 (18x). Total momentum stays zero (servos and welds
    are internal forces): measured max |[P; L]| = 4.6e-9 of the momentum of the commanded
    joint motion alone (seeds 1..3: up to 1.3e-8). Budget 1e-6.
    """
    m, d, lay = mj
    mujoco.mj_resetDataKeyframe(m, d, 0)
    rng = np.random.default_rng(108)
    ctrl = rng.uniform(-0.05, 0.05, size=m.nu)
    # momentum scale: the commanded joint motion with the base at rest, target carried
    key = State(d.qpos[lay.base_qpos : lay.base_qpos + 3].copy(), d.qpos[lay.base_qpos + 3 : lay.base_qpos + 7].copy(),
                d.qpos[lay.joint_qpos].copy(), np.zeros(6), ctrl.copy())
    d_scale = mujoco.MjData(m)
    set_state(m, d_scale, key, lay)
    scale = np.linalg.norm(np.concatenate(mujoco_momentum(m, d_scale)[:2]))
    mujoco.mj_resetDataKeyframe(m, d, 0)
    d.ctrl[:] = ctrl
    worst = worst_momentum = 0.0
    for i in range(500):
        mujoco.mj_step(m, d)
        mujoco.mj_forward(m, d)  # positions after mj_step describe the previous state
        worst = max(worst, _weld_violation(m, d, lay))
        if i % 50 == 49:
            mujoco.mj_subtreeVel(m, d)
            worst_momentum = max(worst_momentum, np.linalg.norm(np.concatenate(mujoco_momentum(m, d)[:2])))
    warnings = {mujoco.mjtWarning(i).name: d.warning[i].number for i in range(mujoco.mjtWarning.mjNWARNING)}
    assert not any(warnings.values()), warnings
    assert np.all(np.isfinite(d.qpos)) and np.all(np.isfinite(d.qvel))
    assert np.abs(d.qvel[lay.joint_dof]).max() > 1e-3  # the arms did move
    assert worst <= 1e-3, worst
    assert worst_momentum <= 1e-6 * scale, (worst_momentum, scale)


def test_mass_matrix_matches_mj_fullM(mj, case):
    """MomentumModel.mass_matrix in [v_b; w_world; theta] equals S^T M_mj S.

    S maps the model's coordinates to MuJoCo's qvel: base angular part R_b^T, and (with the
    target) the target's qvel from MuJoCo's own left-EE Jacobian: v_t = v_e + w_e x (p_t - p_e),
    w_t,body = R_t^T w_e. Without the target, S leaves the target's dofs at rest.
    """
    from mjspace.model.lie import skew
    from mjspace.model.momentum import MomentumModel

    if not hasattr(MomentumModel, "mass_matrix"):
        pytest.skip("MomentumModel.mass_matrix not present")
    m, d, lay = mj
    mom_t, mom_n = case.momentum, MomentumModel(case.chain, include_target=False)
    M = np.zeros((m.nv, m.nv))
    jacp = np.zeros((3, m.nv))
    jacr = np.zeros((3, m.nv))
    bd, td = lay.base_dof, lay.target_dof
    err_t = err_n = 0.0
    for s in case.random_states(seed=109):
        set_state(m, d, s, lay)
        mujoco.mj_fullM(m, d, M)
        n = case.robot.n_joints
        S = np.zeros((m.nv, 6 + n))
        S[bd : bd + 3, :3] = np.eye(3)
        S[bd + 3 : bd + 6, 3:6] = s.base_R.T
        S[lay.joint_dof, 6:] = np.eye(n)
        mujoco.mj_jacSite(m, d, jacp, jacr, lay.ee_site[0])
        Jp, Jr = jacp @ S, jacr @ S  # S has zero target rows, so this drops the target columns
        p_t, p_e = d.xpos[lay.target_body], d.site_xpos[lay.ee_site[0]]
        St = S.copy()
        St[td : td + 3] = Jp - skew(p_t - p_e) @ Jr
        St[td + 3 : td + 6] = d.xmat[lay.target_body].reshape(3, 3).T @ Jr
        kin = case.fk1(s)
        Mt, Mn = mom_t.mass_matrix(kin)[0], mom_n.mass_matrix(kin)[0]
        err_t = max(err_t, np.abs(St.T @ M @ St - Mt).max() / np.abs(Mt).max())
        err_n = max(err_n, np.abs(S.T @ M @ S - Mn).max() / np.abs(Mn).max())
    assert err_t <= 1e-13, err_t  # relative to the largest entry; measured 2.3e-15
    assert err_n <= 1e-13, err_n  # measured 1.4e-15


# ---------------------------------------------------------------------------- bad input
@pytest.mark.parametrize(
    "q",
    [
        [1.0, 1.0, 0.0, 0.0],  # norm sqrt(2)
        [0.0, 0.0, 0.0, 0.0],
        [1.0 + 1e-5, 0.0, 0.0, 0.0],  # just outside UNIT_QUAT_TOL = 1e-6
        [np.nan, 0.0, 0.0, 1.0],
        [np.inf, 0.0, 0.0, 0.0],
        [1.0, 0.0, 0.0],  # wrong length
    ],
)
def test_check_unit_quat_refuses(q):
    with pytest.raises(QuaternionError):
        check_unit_quat(np.array(q))


def test_check_unit_quat_accepts_unit():
    q = np.array([0.5, 0.5, -0.5, 0.5])
    assert np.array_equal(check_unit_quat(q), q)
    check_unit_quat(np.array([1.0 + 5e-7, 0.0, 0.0, 0.0]))  # inside the tolerance


def test_grasp_configuration_refuses_non_unit_quaternion():
    with pytest.raises(QuaternionError, match="target_quat"):
        grasp_configuration(chain(), (2.5, 0.0, 0.0), (1.0, 0.0, 0.0, 0.1))


@pytest.mark.parametrize(
    "target, arm",
    [
        ((6.0, 0.0, 0.0), "left"),  # out of reach of both arms; left is solved first (residual 2.97)
        ((2.0, 2.5, 0.0), "right"),  # left reaches, right does not (best residual 0.418)
    ],
)
def test_grasp_configuration_unreachable_names_the_arm(target, arm):
    with pytest.raises(UnreachableError, match=f"'{arm}'"):
        grasp_configuration(chain(), target)
