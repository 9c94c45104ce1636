"""Properties the analytical model must have, independent of MuJoCo.

Invariances of the manipulability indices, the grasp matrix as rigid-body kinematics, the
quaternion rate matrix, the fast SO(3) gradient against the paper's quaternion gradient,
and the body Jacobians behind the momentum matrices against finite differences.

Every tolerance states the error it was set from (measured here: numpy 2.x, seeded
states) and sits 10-100x above it.
"""

from __future__ import annotations

import numpy as np
import pytest

from helpers_model import (
    N_STATES,
    chain,
    fk1,
    frame_velocity_fd,
    momentum_model,
    random_rotation,
    random_states,
    random_unit_quat,
    twist_step,
)
from mjspace.model.grasp import desired_ee_poses, grasp_matrix, grasp_points
from mjspace.model.lie import mat_to_quat, quat_rate_matrix, quat_to_mat, skew, so3_exp, so3_log
from mjspace.model.manipulability import DEFAULT_STEP, ManipulabilityModel, reference_gradient

STATES = random_states(seed=201)
IDX = list(range(N_STATES))


@pytest.fixture(scope="module")
def manip() -> ManipulabilityModel:
    rate_limit = np.random.default_rng(202).uniform(0.3, 1.0, size=14)  # [rad/s], per joint
    return ManipulabilityModel(chain(), momentum_model(), rate_limit)


def _unit(rng, n=6):
    u = rng.normal(size=n)
    return u / np.linalg.norm(u)


def _rot6(Q, u):
    return np.r_[Q @ u[:3], Q @ u[3:]]


# ---------------------------------------------------------------------------- invariances
INVARIANCE_RTOL = 1e-10  # measured max 1.3e-12 (translation), 2.8e-12 (rotation) over 24 states


@pytest.mark.parametrize("i", IDX)
def test_mw_invariant_under_rigid_translation_and_rotation(manip, i):
    """m^w = det(A^T A)^(-1/2) does not change when the whole closed chain moves rigidly.

    The target is implied by the left EE (kinematics.py), so moving the base moves it too.
    """
    s = STATES[i]
    rng = np.random.default_rng(1000 + i)
    d, Q = rng.uniform(-5, 5, size=3), random_rotation(rng)
    ev = lambda p, R: manip.evaluate(p[None], R[None], s.theta[None], "mw")[0]  # noqa: E731
    m0 = ev(s.base_p, s.base_R)
    assert m0 > 0
    assert abs(ev(s.base_p + d, s.base_R) / m0 - 1) <= INVARIANCE_RTOL
    # rotation about the origin, and about the base (which also translates the rest)
    assert abs(ev(Q @ s.base_p, Q @ s.base_R) / m0 - 1) <= INVARIANCE_RTOL
    assert abs(ev(s.base_p, Q @ s.base_R) / m0 - 1) <= INVARIANCE_RTOL


@pytest.mark.parametrize("i", IDX)
def test_ms_invariant_under_translation_and_co_rotation_only(manip, i):
    """m^s = (u^T A^T A u)^(-1/2): u is fixed in the inertial frame, so a rigid rotation of the
    system changes m^s, unless u rotates with it (then A^T A and u rotate together)."""
    s = STATES[i]
    rng = np.random.default_rng(2000 + i)
    d, Q, u = rng.uniform(-5, 5, size=3), random_rotation(rng), _unit(rng)
    ev = lambda p, R, u: manip.evaluate(p[None], R[None], s.theta[None], "ms", u)[0]  # noqa: E731
    m0 = ev(s.base_p, s.base_R, u)
    assert abs(ev(s.base_p + d, s.base_R, u) / m0 - 1) <= INVARIANCE_RTOL  # measured 5.2e-13
    assert abs(ev(Q @ s.base_p, Q @ s.base_R, _rot6(Q, u)) / m0 - 1) <= INVARIANCE_RTOL  # measured 2.8e-12
    # quarter turns about x, y, z with u left behind change it: measured min (over states) of
    # the largest relative change 0.12 (0.14, 0.17 on other seeds)
    change = max(abs(ev(s.base_p, so3_exp(np.pi / 2 * e) @ s.base_R, u) / m0 - 1) for e in np.eye(3))
    assert change > 1e-2, change


# ---------------------------------------------------------------------------- grasp matrix
def test_grasp_matrix_transpose_is_rigid_body_velocity():
    """G^T [v_t; w_t] = [v_t + w_t x r_i; w_t]_i, and equals the motion of desired_ee_poses
    along the target twist (central differences, h = 1e-5)."""
    rng = np.random.default_rng(203)
    grasp = chain().grasp
    err_direct = err_fd = 0.0
    for _ in range(N_STATES):
        R_t, p_t = random_rotation(rng), rng.uniform(-3, 3, size=3)
        v, w = rng.normal(size=3), rng.normal(size=3)
        r = grasp_points(R_t[None], grasp)[0]
        # grasp points are where desired_ee_poses puts the end effectors
        p_des, _ = desired_ee_poses(p_t, R_t, grasp)
        assert np.abs(p_des - p_t - r).max() <= 1e-14  # measured 2.2e-16
        tw = grasp_matrix(r[None])[0].T @ np.r_[v, w]
        direct = np.concatenate([np.r_[v + np.cross(w, r[k]), w] for k in range(len(grasp))])
        err_direct = max(err_direct, np.abs(tw - direct).max())
        vv, ww = frame_velocity_fd(lambda t: desired_ee_poses(p_t + t * v, so3_exp(t * w) @ R_t, grasp), 1e-5)
        fd = np.concatenate([np.r_[vv[k], ww[k]] for k in range(len(grasp))])
        err_fd = max(err_fd, np.abs(fd - tw).max())
    assert err_direct <= 1e-14, err_direct  # measured 4.4e-16
    assert err_fd <= 1e-8, err_fd  # measured 3.0e-10 (central differences, h = 1e-5)


# ---------------------------------------------------------------------------- quaternion rates
def _qmul(a, b):
    return np.r_[a[0] * b[0] - a[1:] @ b[1:], a[0] * b[1:] + b[0] * a[1:] + np.cross(a[1:], b[1:])]


def _qexp(x):
    th = np.linalg.norm(x)
    return np.r_[np.cos(th / 2), np.sin(th / 2) * x / th]


QRATE_H = 1e-5  # measured max error 8.2e-9 at h = 1e-4, 7.7e-11 at 1e-5, 8.2e-11 at 1e-6
QRATE_TOL = 5e-9  # absolute, |q| = 1, |w| ~ 1.7 rad/s; measured 5.7e-11 at h = 1e-5 (7.7e-11 another seed)


def test_quat_rate_matrix_against_integration():
    """qdot = 1/2 Q(q) w, w inertial: q(t) = quat(exp(t [w]x) R(q)) = exp_q(t w) (x) q."""
    rng = np.random.default_rng(204)
    h = QRATE_H
    err_prod = err_mat = err_misprint = 0.0
    for _ in range(N_STATES):
        q, w = random_unit_quat(rng), rng.normal(size=3)
        Q = quat_rate_matrix(q)
        assert np.abs(Q.T @ q).max() <= 1e-15  # Q's columns are tangent to the unit sphere; measured 5.6e-17
        an = 0.5 * Q @ w
        fd = (_qmul(_qexp(h * w), q) - _qmul(_qexp(-h * w), q)) / (2 * h)
        err_prod = max(err_prod, np.abs(fd - an).max())

        def q_of(t):
            qq = mat_to_quat(so3_exp(t * w) @ quat_to_mat(q))
            return qq if qq @ q > 0 else -qq  # same hemisphere as q

        fd2 = (q_of(h) - q_of(-h)) / (2 * h)
        err_mat = max(err_mat, np.abs(fd2 - an).max())
        # the paper's printed lower block "eta I - e e^T" is wrong (READING.md)
        misprint = np.vstack([-q[None, 1:], q[0] * np.eye(3) - np.outer(q[1:], q[1:])])
        err_misprint = max(err_misprint, np.abs(0.5 * misprint @ w - fd).max())
    assert err_prod <= QRATE_TOL, err_prod
    assert err_mat <= QRATE_TOL, err_mat
    assert err_misprint > 1e-2, err_misprint  # measured 1.3


# ---------------------------------------------------------------------------- gradients
def _quaternion_partials(manip, s, index, u, step=DEFAULT_STEP):
    """dm/dq_i (4,) the paper's way: perturb one component, evaluate at q/|q|."""
    g = np.zeros(4)
    for k in range(4):
        e = np.zeros(4)
        e[k] = step
        mp, mm = (
            manip.evaluate(s.base_p[None], quat_to_mat((s.base_q + sg * e) / np.linalg.norm(s.base_q + sg * e))[None],
                           s.theta[None], index, u)[0]
            for sg in (1.0, -1.0)
        )
        g[k] = (mp - mm) / (2 * step)
    return g


# Roundoff floor of the central differences. m is computed through J^+ (a solve with J J^T),
# so its relative rounding grows like eps cond(J)^2, and a central difference at step h
# carries noise ~ m eps cond(J)^2 / h whatever the derivative's size. Measured over 3 x 24
# states (seeds 201, 7, 301), every discrepancy below, in units of this floor, is <= 0.35:
# fast - reference, joint part: 0.32 (m^w), 0.16 (m^s); base rotation of m^s: 0.21; the
# exactly-zero entries: 0.23 (dr_b), 0.35 (dq_b) for m^w, 0.14 (dr_b), 0.14 (q . dm/dq) for
# m^s. Against a Richardson-extrapolated SO(3) derivative both paths show noise of this
# size (state with cond(J) = 240: fast 1.1e-6 m, reference 8.5e-7 m): roundoff, not a
# model error. Budget: 10 floors (about 30x).
#
# The brief's plain relative test (1e-6 of |gradient|) holds for the joint part at the
# default step (measured 5.2e-8) but not for dm^s/dw_b, whose size is unrelated to the
# floor: 4.4e-7, 3.7e-7, 8.2e-7 worst per seed, and 1.06e-6 with another draw of u (seed 7).
# At step 1e-5 the floor is 10x lower and the relative agreement is 1.0e-7 at worst: the
# relative 1e-6 test is made there.
FLOOR_BUDGET = 10.0
GRAD_RTOL = 1e-6
EPS = np.finfo(float).eps


def _floor(s, m, step):
    """m eps cond(J)^2 / step: the roundoff floor of a central difference of m at this state."""
    from mjspace.model.momentum import generalized_jacobian

    kin = fk1(s)
    Jb, Jm = chain().jacobians(kin)
    sv = np.linalg.svd(generalized_jacobian(Jb, Jm, momentum_model().matrices(kin))[0], compute_uv=False)
    return m * EPS * (sv[0] / sv[-1]) ** 2 / step


@pytest.mark.parametrize("index", ["mw", "ms"])
def test_gradient_matches_reference_gradient(manip, index):
    """ManipulabilityModel.gradient (SO(3), batched) vs the paper's 42-evaluation quaternion version."""
    rng = np.random.default_rng(205)
    worst = dict(m=0.0, th_rel=0.0, th_floor=0.0, w_floor=0.0)
    for s in STATES:
        u = _unit(rng) if index == "ms" else None
        m, g_xb, g_th = manip.gradient(s.base_p, s.base_R, s.theta, index, u)
        m_ref, g_xb_ref, g_th_ref = reference_gradient(manip, s.base_p, s.base_q, s.theta, index, u)
        fl = _floor(s, m_ref, DEFAULT_STEP)
        worst["m"] = max(worst["m"], abs(m / m_ref - 1))
        worst["th_rel"] = max(worst["th_rel"], np.linalg.norm(g_th - g_th_ref) / np.linalg.norm(g_th_ref))
        worst["th_floor"] = max(worst["th_floor"], np.abs(g_th - g_th_ref).max() / fl)
        if index == "mw":
            # the fast path does not perturb the base at all for m^w: exactly zero by construction
            assert not np.any(g_xb)
        else:
            assert not np.any(g_xb[:3])  # translation is never perturbed
            worst["w_floor"] = max(worst["w_floor"], np.linalg.norm(g_xb[3:] - g_xb_ref[3:]) / fl)
    assert worst["m"] <= 1e-12, worst  # same function value; measured 1.1e-13
    assert worst["th_rel"] <= GRAD_RTOL, worst  # measured 5.2e-8
    assert worst["th_floor"] <= FLOOR_BUDGET, worst
    assert worst["w_floor"] <= FLOOR_BUDGET, worst


@pytest.mark.parametrize("index", ["mw", "ms"])
def test_gradient_matches_reference_gradient_relative_at_larger_step(manip, index):
    step = 1e-5
    rng = np.random.default_rng(205)
    worst_th = worst_w = 0.0
    for s in STATES:
        u = _unit(rng) if index == "ms" else None
        _, g_xb, g_th = manip.gradient(s.base_p, s.base_R, s.theta, index, u, step=step)
        _, g_xb_ref, g_th_ref = reference_gradient(manip, s.base_p, s.base_q, s.theta, index, u, step=step)
        worst_th = max(worst_th, np.linalg.norm(g_th - g_th_ref) / np.linalg.norm(g_th_ref))
        if index == "ms":
            worst_w = max(worst_w, np.linalg.norm(g_xb[3:] - g_xb_ref[3:]) / np.linalg.norm(g_xb_ref[3:]))
    assert worst_th <= GRAD_RTOL, worst_th  # measured 5.7e-9
    assert worst_w <= GRAD_RTOL, worst_w  # measured 7.5e-8 (1.0e-7 on seed 301)


def test_mw_gradient_wrt_base_pose_is_zero(manip):
    """The 7 base entries of the paper's 21 (dm^w/dr_b, dm^w/dq_b) vanish; the joint ones do not.

    Measured max |entry| over the 24 states: 0.16 floors (dr_b) and 0.23 floors (dq_b); in
    absolute terms up to 1.5e-6 m and 1.6e-6 m, at the state with cond(J) = 240.
    """
    worst_r = worst_q = 0.0
    smallest_joint = np.inf
    for s in STATES:
        m, g_xb_ref, g_th_ref = reference_gradient(manip, s.base_p, s.base_q, s.theta, "mw")
        fl = _floor(s, m, DEFAULT_STEP)
        g_q = _quaternion_partials(manip, s, "mw", None)
        worst_r = max(worst_r, np.abs(g_xb_ref[:3]).max() / fl)
        worst_q = max(worst_q, np.abs(g_q).max() / fl)
        smallest_joint = min(smallest_joint, np.linalg.norm(g_th_ref) / m)
    assert worst_r <= FLOOR_BUDGET, worst_r
    assert worst_q <= FLOOR_BUDGET, worst_q
    assert smallest_joint > 1e-2, smallest_joint  # measured min 1.5 (|dm/dtheta| / m): the joint entries are real


def test_ms_gradient_only_translation_vanishes(manip):
    """For m^s: dm/dr_b = 0 but dm/dw_b is not (u is fixed in the inertial frame); the radial
    quaternion direction (q . dm/dq) is 0 because m is evaluated at q/|q|."""
    rng = np.random.default_rng(207)
    worst_r = worst_radial = 0.0
    smallest_w = np.inf
    for s in STATES:
        u = _unit(rng)
        m, g_xb_ref, _ = reference_gradient(manip, s.base_p, s.base_q, s.theta, "ms", u)
        fl = _floor(s, m, DEFAULT_STEP)
        g_q = _quaternion_partials(manip, s, "ms", u)
        worst_r = max(worst_r, np.abs(g_xb_ref[:3]).max() / fl)
        worst_radial = max(worst_radial, abs(g_q @ s.base_q) / fl)
        smallest_w = min(smallest_w, np.linalg.norm(g_xb_ref[3:]) / m)
    assert worst_r <= FLOOR_BUDGET, worst_r
    assert worst_radial <= FLOOR_BUDGET, worst_radial
    assert smallest_w > 1e-3, smallest_w  # measured min 0.14 (|dm/dw_b| / m): the rotation entries are real


# ---------------------------------------------------------------------------- body Jacobians
BODY_FD_H = 1e-5  # measured max relative error 2.2e-8 at 1e-4, 2.0e-10 at 1e-5, 5.4e-10 at 1e-6
BODY_FD_RTOL = 1e-8  # relative to the largest body velocity; measured 9.6e-11 (v), 1.1e-10 (w)


def test_body_jacobians_against_finite_differences():
    """d/dt of every body's centre of mass and rotation (base, 14 links, carried target)
    along a random motion equals Jv, Jw times [xdot_b; thetadot]: the matrices H are sums
    over exactly these (momentum.py), so this checks H_b, H_m's kinematic part."""
    ch, mom = chain(), momentum_model()
    err_v = err_w = 0.0
    for s in random_states(seed=208):
        kin = fk1(s)
        Jv, Jw, _, _ = mom.body_jacobians(kin)
        qd = np.r_[s.xdot_b, s.thetadot]

        def pose(t, s=s):
            R, c = mom.body_frames(ch.fk1(*twist_step(s, t, s.xdot_b, s.thetadot)))
            return c[0], R[0]

        v, w = frame_velocity_fd(pose, BODY_FD_H)
        err_v = max(err_v, np.abs(v - Jv[0] @ qd).max() / np.abs(v).max())
        err_w = max(err_w, np.abs(w - Jw[0] @ qd).max() / np.abs(w).max())
    assert err_v <= BODY_FD_RTOL, err_v
    assert err_w <= BODY_FD_RTOL, err_w


def test_momentum_matrices_are_sums_over_bodies():
    """H_b, H_m about a random point equal sum_i [m_i Jv_i; I_i Jw_i + m_i (c_i - o) x Jv_i],
    recomputed here body by body from body_jacobians, and H about o' follows the
    transport rule L_o' = L_o + (o - o') x P."""
    mom = momentum_model()
    rng = np.random.default_rng(209)
    err = err_transport = 0.0
    for s in random_states(seed=210, n=8):
        kin = fk1(s)
        o, o2 = rng.uniform(-3, 3, size=3), rng.uniform(-3, 3, size=3)
        Jv, Jw, R, c = mom.body_jacobians(kin)
        H = np.zeros((6, 20))
        for b in range(len(mom.mass)):
            Ib = R[0, b] @ mom.inertia[b] @ R[0, b].T
            H[:3] += mom.mass[b] * Jv[0, b]
            H[3:] += Ib @ Jw[0, b] + mom.mass[b] * skew(c[0, b] - o) @ Jv[0, b]
        mm = mom.matrices(kin, point=o[None])
        Hm = np.concatenate([mm.H_b[0], mm.H_m[0]], axis=1)
        err = max(err, np.abs(Hm - H).max() / np.abs(H).max())
        mm2 = mom.matrices(kin, point=o2[None])
        H2 = np.concatenate([mm2.H_b[0], mm2.H_m[0]], axis=1)
        moved = Hm.copy()
        moved[3:] += skew(o - o2) @ Hm[:3]
        err_transport = max(err_transport, np.abs(H2 - moved).max() / np.abs(H2).max())
    assert err <= 1e-13, err  # measured 1.8e-16
    assert err_transport <= 1e-13, err_transport  # measured 3.7e-16


# ---------------------------------------------------------------------------- so3_log
SO3_LOG_TOL = 1e-13  # [rad]; a correct log (MuJoCo's mju_mat2Quat + mju_quat2Vel) measures <= 1.4e-15 here


def _mujoco_log(R):
    import mujoco

    q, v = np.empty(4), np.empty(3)
    mujoco.mju_mat2Quat(q, np.ascontiguousarray(R).reshape(9))
    mujoco.mju_quat2Vel(v, q, 1.0)
    return v


@pytest.mark.parametrize("gap", [1e-2, 1e-3, 1.01e-4, 9e-5, 1e-5, 1e-6, 1e-7])
def test_so3_log_inverts_so3_exp_near_pi(gap):
    """log(exp(w)) = w for |w| = pi - gap: the pose errors (controllers, IK, welds) and the FD helpers use it.

    The problem is well conditioned there (MuJoCo's quaternion route gets <= 1.4e-15 at every
    gap, checked below). lie.so3_log measured (50 random axes): 2.1e-11 (gap 1e-2), 2.4e-9
    (1e-3), 1.6e-7 (1.01e-4): the general branch's th / (2 sin th) amplifies the arccos
    rounding as eps / gap^2; and 1.8e-4, 1.9e-5, 1.8e-6, 2.1e-7 (gaps 9e-5 .. 1e-7): the
    near-pi branch reads the axis off (R + I)/2, which is not symmetric, so its antisymmetric
    part sin(th)/2 [a]x tilts the axis by O(gap). See the report.
    """
    rng = np.random.default_rng(211)
    worst = worst_ref = 0.0
    for _ in range(50):
        w = (np.pi - gap) * _unit(rng, 3)
        R = so3_exp(w)
        worst = max(worst, np.linalg.norm(so3_log(R) - w))
        worst_ref = max(worst_ref, np.linalg.norm(_mujoco_log(R) - w))
    assert worst_ref <= SO3_LOG_TOL, worst_ref  # the budget is achievable
    assert worst <= SO3_LOG_TOL, worst


def test_so3_log_inverts_so3_exp_away_from_pi():
    rng = np.random.default_rng(212)
    worst = 0.0
    for th in [1e-9, 1e-7, 1e-5, 1e-3, 0.1, 1.0, 2.0, 2.5]:
        for _ in range(20):
            w = th * _unit(rng, 3)
            worst = max(worst, np.linalg.norm(so3_log(so3_exp(w)) - w) / th)
    assert worst <= 1e-13, worst  # relative; measured 1.2e-15
