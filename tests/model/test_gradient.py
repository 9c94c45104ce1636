"""The online path (ChainEvaluator) against the reference implementation, and its exact gradient
against the paper's central differences (reference_gradient, Eq. 23).

FD error budget of the reference, measured here on 8 random states with cond(J) 8-37
(relative error of [dm/dtheta; dm/dw_b] against the exact gradient, max over states):

    step   1e-7     1e-6 (default)   1e-5     1e-4
    m^s    1.9e-7   1.6e-8           1.6e-9   1.4e-7
    m^w    3.1e-7   2.3e-8           2.1e-9   3.4e-8

Round-off falls as 1/step and truncation rises as step^2, and the discrepancy traces that
V with its bottom (~1e-9) at 1e-5: the analytic gradient is exact and the differences are
the finite differences' own error. Tolerances below sit 10-50x above the measured values.
"""

from __future__ import annotations

import numpy as np
import pytest

from helpers_model import CASES, make_case
from mjspace.control import TaskModel
from mjspace.model.grasp import desired_ee_poses, ee_pose_error, grasp_matrix, grasp_points
from mjspace.model.kinematics import ChainModel
from mjspace.model.lie import mat_to_quat, so3_exp, so3_log
from mjspace.model.evaluator import ChainEvaluator, rotation_vectors
from mjspace.model.manipulability import (
    ManipulabilityModel,
    index_s,
    index_w,
    manipulability_matrix,
    reference_gradient,
)
from mjspace.model.momentum import MomentumModel, generalized_jacobian
from mjspace.robot.description import paper_robot
from mjspace.scenario.settings import ControllerSettings

REF_RTOL = 1e-6  # the brief's bar; measured max 2.3e-8 at the default step (table above)
BEST_RTOL = 5e-8  # at step 1e-5, the bottom of the FD error; measured max 2.1e-9
MODEL_RTOL = 1e-12  # online path vs batched reference model; measured <= 5e-13 (M), 1e-15 (J)


@pytest.fixture(scope="module", params=CASES)
def setup(request, tmp_path_factory):
    """The online path on every robot of helpers_model.CASES (paper, three_arm, single_arm, a user MJCF)."""
    ch = make_case(request.param, tmp_path_factory.mktemp("user_robot")).chain
    mom = MomentumModel(ch, include_target=True)
    rate = np.random.default_rng(3).uniform(0.3, 1.0, ch.n)  # per joint, so W is not a multiple of I
    return ch, mom, ManipulabilityModel(ch, mom, rate), ChainEvaluator(ch, mom, rate)


def _states(ev, seed, n):
    """Random non-singular states: sigma_min(J) > 0.05 (the closed loop damps below 1e-3)."""
    rng = np.random.default_rng(seed)
    out = []
    while len(out) < n:
        th = rng.uniform(-2.0, 2.0, ev.n)
        bp, bR = rng.uniform(-2.0, 2.0, 3), so3_exp(rng.normal(size=3))
        st = ev.state(bp, bR, th)
        if np.linalg.svd(st.J, compute_uv=False)[-1] > 0.05:
            u = rng.normal(size=6)
            out.append((bp, bR, th, u / np.linalg.norm(u)))
    return out


def _rel(a, b):
    return np.linalg.norm(a - b) / np.linalg.norm(b)


def test_online_model_equals_the_batched_model(setup):
    """J, J_m, G, M, H_bc, H_mc, end-effector and target poses: same functions, other route."""
    ch, mom, man, ev = setup
    for bp, bR, th, _ in _states(ev, 1, 6):
        st = ev.state(bp, bR, th)
        kin = ch.fk1(bp, bR, th)
        Jb, Jm = ch.jacobians(kin)
        mm = mom.matrices(kin)
        J = generalized_jacobian(Jb, Jm, mm)[0]
        G = grasp_matrix(grasp_points(kin.target_R, ch.grasp))[0]
        M = manipulability_matrix(J[None], G[None], ev.w_diag)[0]
        Hb, Hm = ev.momentum_matrices(st)
        assert np.abs(st.J - J).max() <= MODEL_RTOL * np.abs(J).max()
        assert np.abs(ev.joint_jacobian(st) - Jm[0]).max() <= MODEL_RTOL * np.abs(Jm).max()
        assert np.abs(st.GT - G.T).max() <= MODEL_RTOL
        assert np.abs(ev.manipulability(st) - M).max() <= 1e-11 * np.abs(M).max()
        assert np.abs(Hb - mm.H_b[0]).max() <= MODEL_RTOL * np.abs(mm.H_b).max()
        assert np.abs(Hm - mm.H_m[0]).max() <= MODEL_RTOL * np.abs(mm.H_b).max()
        assert np.abs(st.ee_p - kin.ee_p[0]).max() <= 1e-13 and np.abs(st.ee_R - kin.ee_R[0]).max() <= 1e-13
        assert np.abs(st.target_R - kin.target_R[0]).max() <= 1e-13
        assert abs(ev.index_w(M) / index_w(M[None])[0] - 1) <= 1e-12
        u = np.ones(6) / np.sqrt(6)
        assert abs(ev.index_s(M, u) / index_s(M[None], u)[0] - 1) <= 1e-12


@pytest.mark.parametrize("index", ["mw", "ms"])
def test_exact_gradient_equals_reference_central_differences(setup, index):
    """The paper's 42 sequential evaluations (quaternion perturbation) vs the exact gradient,
    joints and base rotation together, at the default step and at the best step."""
    _, _, man, ev = setup
    worst = {1e-6: 0.0, 1e-5: 0.0}
    for bp, bR, th, u in _states(ev, 2, 5):
        m, g_xb, g_th = ev.gradient(ev.state(bp, bR, th), index, u if index == "ms" else None)
        for h in worst:
            m_r, gx_r, gt_r = reference_gradient(man, bp, mat_to_quat(bR), th, index, u if index == "ms" else None, h)
            assert abs(m / m_r - 1) <= 1e-12
            worst[h] = max(worst[h], _rel(np.r_[g_th, g_xb[3:]], np.r_[gt_r, gx_r[3:]]))
    assert worst[1e-6] <= REF_RTOL, worst
    assert worst[1e-5] <= BEST_RTOL, worst


def test_mw_base_gradient_is_exactly_zero_and_the_reference_agrees(setup):
    """dm^w/dx_b = 0 (rigid motions leave det M unchanged): exactly 0 on the exact path; the
    reference's 7 base entries (r_b, q_b) are FD noise, below 1e-6 of the joint gradient."""
    _, _, man, ev = setup
    for bp, bR, th, _ in _states(ev, 3, 3):
        _, g_xb, g_th = ev.gradient(ev.state(bp, bR, th), "mw")
        assert not np.any(g_xb)
        _, gx_r, gt_r = reference_gradient(man, bp, mat_to_quat(bR), th, "mw")
        assert np.abs(gx_r).max() <= 1e-6 * np.linalg.norm(gt_r)  # measured ~1e-13 relative


def test_ms_base_gradient_translation_zero_rotation_real(setup):
    _, _, man, ev = setup
    for bp, bR, th, u in _states(ev, 4, 3):
        m, g_xb, _ = ev.gradient(ev.state(bp, bR, th), "ms", u)
        assert not np.any(g_xb[:3])
        assert np.linalg.norm(g_xb[3:]) > 1e-3 * m  # u is fixed in the inertial frame: attitude matters


def test_so3_and_quaternion_perturbations_agree(setup):
    """dm^s/dw_b three ways: SO(3) central differences (ManipulabilityModel.gradient),
    the paper's quaternion partials mapped by 1/2 dm/dq Q(q), and the invariance formula."""
    _, _, man, ev = setup
    worst_fd = worst_exact = 0.0
    for bp, bR, th, u in _states(ev, 5, 4):
        _, gx_so3, _ = man.gradient(bp, bR, th, "ms", u)
        _, gx_q, _ = reference_gradient(man, bp, mat_to_quat(bR), th, "ms", u)
        _, gx_ex, _ = ev.gradient(ev.state(bp, bR, th), "ms", u)
        worst_fd = max(worst_fd, _rel(gx_so3[3:], gx_q[3:]))
        worst_exact = max(worst_exact, _rel(gx_ex[3:], gx_so3[3:]))
    assert worst_fd <= REF_RTOL, worst_fd  # measured ~1e-8
    assert worst_exact <= REF_RTOL, worst_exact


@pytest.mark.parametrize("index", ["mw", "ms"])
def test_task_rate_gradient_fast_equals_reference(index):
    """TaskModel's total rate gradient (Eq. 21) on the fast path vs the reference path."""
    ch = ChainModel(paper_robot())
    fast = TaskModel(ch, ControllerSettings(index=index, gradient="fast"))
    ref = TaskModel(ch, ControllerSettings(index=index, gradient="reference"))
    for bp, bR, th, u in _states(fast.eval, 6, 3):
        tgt_p = fast.eval.state(bp, bR, th).target_p + 0.01
        args = (bp, bR, th, tgt_p, np.eye(3), np.r_[0.05, 0.02, 0.0, 0.0, 0.0, 0.01])
        a, b = fast.terms(*args), ref.terms(*args)
        assert _rel(a.grad, b.grad) <= REF_RTOL
        assert np.array_equal(a.J, b.J) and np.array_equal(a.rhs, b.rhs)


def test_task_terms_match_the_public_model():
    """terms() pieces against grasp/kinematics/manipulability functions computed directly."""
    ch = ChainModel(paper_robot())
    s = ControllerSettings(index="ms")
    task = TaskModel(ch, s)
    mom = MomentumModel(ch, include_target=True)
    for bp, bR, th, _ in _states(task.eval, 7, 3):
        ref_p, ref_R = np.array([1.8, 0.1, 0.05]), so3_exp(np.array([0.01, -0.02, 0.03]))
        tw = np.r_[0.03, -0.01, 0.02, 0.0, 0.01, 0.0]
        t = task.terms(bp, bR, th, ref_p, ref_R, tw, need_gradient=False)
        kin = ch.fk1(bp, bR, th)
        Jb, Jm = ch.jacobians(kin)
        J = generalized_jacobian(Jb, Jm, mom.matrices(kin))[0]
        p_des, R_des = desired_ee_poses(ref_p, ref_R, ch.grasp)
        e = ee_pose_error(p_des, R_des, kin.ee_p[0], kin.ee_R[0]).reshape(-1)
        G = grasp_matrix(grasp_points(ref_R[None], ch.grasp))[0]
        assert np.abs(t.J - J).max() <= 1e-13
        assert np.abs(t.e - e).max() <= 1e-13
        assert np.abs(t.G - G).max() <= 1e-15
        assert np.abs(t.rhs - (G.T @ tw + s.feedback_gain * e)).max() <= 1e-12
        sv = np.linalg.svd(J, compute_uv=False)
        assert abs(t.sigma_min - sv[-1]) <= 1e-12
        assert t.grad is None


@pytest.mark.parametrize("include_target", [True, False])
def test_online_model_without_the_target_and_in_the_base_frame(include_target):
    """The momentum model without the target's mass, and the base-frame task Jacobian J_m."""
    ch = ChainModel(paper_robot())
    task = TaskModel(ch, ControllerSettings(index="mw"), include_target=include_target, frame="base")
    mom = MomentumModel(ch, include_target=include_target)
    for bp, bR, th, _ in _states(task.eval, 9, 3):
        st = task.eval.state(bp, bR, th)
        kin = ch.fk1(bp, bR, th)
        Jb, Jm = ch.jacobians(kin)
        J = generalized_jacobian(Jb, Jm, mom.matrices(kin))[0]
        assert np.abs(st.J - J).max() <= MODEL_RTOL * np.abs(J).max()
        t = task.terms(bp, bR, th, np.array([1.5, 0.0, 0.0]), np.eye(3), np.zeros(6))
        np.testing.assert_allclose(t.J, Jm[0], rtol=0, atol=1e-13)


def test_rotation_vectors_equal_so3_log_everywhere():
    rng = np.random.default_rng(8)
    Rs = [so3_exp(a * rng.normal(size=(20, 3)) / np.sqrt(3)) for a in (1e-9, 1e-4, 0.5, 2.0, 3.1)]
    Rs.append(np.stack([np.eye(3), np.diag([1.0, -1, -1]), np.diag([-1.0, 1, -1]), np.diag([-1.0, -1, 1])]))
    for R in Rs:
        assert np.abs(rotation_vectors(R) - so3_log(R)).max() <= 1e-14
