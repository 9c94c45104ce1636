"""The initial grasp configuration: min ||theta||^2 s.t. both end effectors on their grasp frames.

Checked independently of mjspace.model.ik: the pose residual by the analytical FK and by MuJoCo's
own site poses; first-order optimality (KKT) on the self-motion manifold, per arm,
(I - J^+ J) theta = 0; second-order (a local minimum) by walking along the manifold; and
determinism for a fixed seed.
"""

from __future__ import annotations

from functools import cache

import mujoco
import numpy as np
import pytest

from helpers_model import chain, layout, load_model
from mjspace.model.ik import RESIDUAL_TOL, grasp_configuration, halton_points
from mjspace.model.lie import so3_log

TARGETS = [(2.5, 0.0, 0.0), (2.0, 0.0, 0.0), (1.5, 0.0, 0.0)]
SEEDS = [0, 1]
POSE_TOL = 1e-12  # [m] / [rad]; measured max 8.9e-16 (analytical FK), 4.8e-15 (MuJoCo sites)
KKT_TOL = 1e-12  # |(I - J^+ J) theta| [rad] per arm; measured max 2.1e-14 (seed 0, all targets)


@cache
def _solve(target, seed):
    theta, res = grasp_configuration(chain(), target, seed=seed)
    theta.setflags(write=False)
    return theta, res


def _target_T(target):
    T = np.eye(4)
    T[:3, 3] = target
    return T


def _arm(theta7, k):
    """EE pose and the arm's 6x7 Jacobian with the base at rest at the origin, other arm at 0."""
    ch = chain()
    full = np.zeros(ch.n)
    full[ch.slices[k]] = theta7
    kin = ch.fk1(np.zeros(3), np.eye(3), full)
    _, Jm = ch.jacobians(kin)
    return kin.ee_p[0, k], kin.ee_R[0, k], Jm[0, 6 * k : 6 * k + 6, ch.slices[k]]


def _pose_error(theta7, k, Td):
    p, R, J = _arm(theta7, k)
    return np.r_[Td[:3, 3] - p, so3_log(Td[:3, :3] @ R.T)], J


@pytest.mark.parametrize("target", TARGETS)
def test_grasp_residual(target):
    theta, res = _solve(target, 0)
    assert theta.shape == (14,) and np.all(np.isfinite(theta))
    assert res <= RESIDUAL_TOL == 1e-10
    ch = chain()
    worst = 0.0
    for k in range(ch.n_arms):
        Td = _target_T(target) @ ch.grasp[k]  # T_e = T_t tTe, built here, not by grasp.py
        e, _ = _pose_error(theta[ch.slices[k]], k, Td)
        worst = max(worst, np.abs(e).max())
    assert worst <= POSE_TOL, worst


@pytest.mark.parametrize("target", TARGETS)
def test_grasp_residual_in_mujoco(target):
    """MuJoCo, base at the origin and the target where asked: each EE site sits on its grasp site."""
    theta, _ = _solve(target, 0)
    m = load_model()
    d = mujoco.MjData(m)
    lay = layout(m)
    d.qpos[lay.base_qpos : lay.base_qpos + 7] = [0, 0, 0, 1, 0, 0, 0]
    d.qpos[lay.joint_qpos] = theta
    d.qpos[lay.target_qpos : lay.target_qpos + 7] = [*target, 1, 0, 0, 0]
    mujoco.mj_kinematics(m, d)
    worst = 0.0
    for se, sg in zip(lay.ee_site, lay.grasp_site):
        worst = max(
            worst,
            np.abs(d.site_xpos[se] - d.site_xpos[sg]).max(),
            np.abs(so3_log(d.site_xmat[se].reshape(3, 3) @ d.site_xmat[sg].reshape(3, 3).T)).max(),
        )
    assert worst <= POSE_TOL, worst  # measured 4.8e-15


@pytest.mark.parametrize("seed", SEEDS)
@pytest.mark.parametrize("target", TARGETS)
def test_grasp_is_kkt_point_of_min_norm(target, seed):
    """Stationary on the self-motion manifold: theta lies in the row space of each arm's J."""
    theta, res = _solve(target, seed)
    assert res <= RESIDUAL_TOL
    ch = chain()
    for k, arm in enumerate(ch.robot.arms):
        t = theta[ch.slices[k]]
        _, _, J = _arm(t, k)
        kkt = np.linalg.norm((np.eye(7) - np.linalg.pinv(J) @ J) @ t)
        assert kkt <= KKT_TOL, (arm.name, kkt, np.linalg.norm(t))


@pytest.mark.parametrize("target", TARGETS)
def test_grasp_is_local_minimum_along_the_manifold(target):
    """Walking +-1e-3 rad along the self-motion direction and projecting back onto the grasp
    (Newton, residual <= 1e-14) raises ||theta||^2: measured increases 7.3e-7 .. 1.1e-6
    (about 0.73 .. 1.1 delta^2), both directions, every arm and target."""
    theta, _ = _solve(target, 0)
    ch = chain()
    delta = 1e-3
    for k, arm in enumerate(ch.robot.arms):
        Td = _target_T(target) @ ch.grasp[k]
        t = theta[ch.slices[k]]
        _, _, J = _arm(t, k)
        null = np.linalg.svd(J)[2][-1]
        for sign in (1.0, -1.0):
            tp = t + sign * delta * null
            for _ in range(20):
                e, Jp = _pose_error(tp, k, Td)
                tp = tp + np.linalg.pinv(Jp) @ e
            assert np.abs(_pose_error(tp, k, Td)[0]).max() <= 1e-13  # back on the manifold; measured 4.1e-16
            increase = tp @ tp - t @ t
            assert increase > 0.1 * delta**2, (arm.name, sign, increase)


def test_grasp_is_deterministic():
    a, ra = grasp_configuration(chain(), TARGETS[0], seed=0)
    b, rb = _solve(TARGETS[0], 0)
    assert np.array_equal(a, b) and ra == rb


@pytest.mark.parametrize("target", TARGETS)
def test_grasp_does_not_depend_on_the_seed(target):
    """The minimum-norm grasp is one point: other seeds of the multi-start must find it too.

    Measured: seeds 0..5 agree to 7.8e-16 at [2.5, 0, 0] and [2.0, 0, 0].
    """
    a, _ = _solve(target, 0)
    b, _ = _solve(target, 1)
    assert abs(np.linalg.norm(a) - np.linalg.norm(b)) <= 1e-12, (np.linalg.norm(a), np.linalg.norm(b))
    assert np.abs(a - b).max() <= 1e-10


def test_keyframe_is_the_min_norm_grasp():
    """The MJCF keyframe 'grasp' holds grasp_configuration at [2.5, 0, 0] (printed to 15 digits)."""
    m = load_model()
    lay = layout(m)
    key = m.key_qpos[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_KEY, "grasp")]
    theta, _ = _solve(TARGETS[0], 0)
    assert np.abs(key[lay.joint_qpos] - theta).max() <= 1e-12  # measured 4.0e-15


@pytest.mark.parametrize("d", [1, 3, 6, 7, 11])
def test_halton_points_are_scipys_bit_for_bit(d):
    """The IK's starting cover is computed here instead of by scipy.stats (45 MB of resident memory
    for every run); the grasps stay bit-identical only if the points are scipy's to the last bit."""
    from scipy.stats import qmc

    for n in (1, 2, 33, 257):
        want = qmc.Halton(d=d, scramble=False).random(n)
        assert halton_points(d, n).tobytes() == want.tobytes(), (d, n)


def test_the_arms_side_by_side_are_each_arm_alone():
    """The solver iterates every arm's seeds in one FK pass (ik._arm_errors); each arm's pose
    errors and Jacobian must be bit for bit those of a pass with the other arms at zero (the
    solver's per-arm arithmetic, as before the arms shared a pass)."""
    from mjspace.model.grasp import desired_ee_poses
    from mjspace.model.ik import _arm_errors

    ch = chain()
    p_des, R_des = desired_ee_poses(np.array(TARGETS[0]), np.eye(3), ch.grasp)
    theta = np.random.default_rng(3).uniform(-np.pi, np.pi, size=(129, ch.n))
    together = _arm_errors(ch, theta, p_des, R_des)
    for k, sl in enumerate(ch.slices):
        alone = np.zeros_like(theta)
        alone[:, sl] = theta[:, sl]
        e, J = _arm_errors(ch, alone, p_des, R_des)[k]
        assert np.array_equal(together[k][0], e) and np.array_equal(together[k][1], J), k


def test_another_branch_of_a_cached_grasp_is_the_fresh_solution():
    """The cache keeps every arm's minima: branch 1 asked after branch 0 equals branch 1 solved from
    an empty cache, bit for bit, and differs from branch 0."""
    from mjspace.model import ik

    target = (2.0, 0.1, 0.0)
    ik._CACHE.clear()
    zero, _ = grasp_configuration(chain(), target)
    after, r_after = grasp_configuration(chain(), target, branch=1)
    ik._CACHE.clear()
    fresh, r_fresh = grasp_configuration(chain(), target, branch=1)
    assert np.array_equal(after, fresh) and r_after == r_fresh
    assert np.abs(after - zero).max() > 1e-3
