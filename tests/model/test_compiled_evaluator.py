"""The compiled online model (numba, CompiledChainEvaluator) against the numpy one it replaces
in the controllers (ChainEvaluator, itself tested against the batched reference model in
test_gradient.py), quantity by quantity, at random states and references.

Budgets: round-off. Measured over these states of the paper robot (max |difference| relative
to the quantity's largest entry; the three-arm and single-arm robots pass the same budgets): frames, S, Xi, H, K, Js, J, G^T, J J^T <= 4.6e-15 (K); Z, Y, M <= 3.5e-14;
the rate gradients 5.0e-14; m^w 3.5e-14 and m^s 1.7e-14 relative; lambda_min(J J^T) 2.2e-16
of lambda_max; e and rhs 4.9e-16, H_bc 4.7e-16, H_mc 1.9e-15; sigma_min 1.0e-14 absolute. The budgets are about 20x
those: an algorithmic difference (a wrong term, sign or body) fails them, the order of the
floating-point operations does not.
"""

from __future__ import annotations

import numpy as np
import pytest

from mjspace.control import TaskModel
from mjspace.model.compiled_evaluator import CompiledChainEvaluator, CompiledChainState
from mjspace.model.evaluator import ChainEvaluator
from mjspace.model.kinematics import ChainModel
from mjspace.model.lie import so3_exp
from mjspace.model.momentum import MomentumModel
from mjspace.robot.description import ROBOT_NAMES, packaged_robot, paper_robot
from mjspace.scenario.settings import ControllerSettings

STATE_RTOL = 1e-13  # kinematics, inertias, J, G^T (measured <= 4.6e-15)
DERIVED_RTOL = 1e-12  # M and its factors, indices, gradients: one or two solves further (<= 5.0e-14)
ARRAYS = (
    "frames",
    "S",
    "Xi",
    "H",
    "K",
    "Js",
    "J",
    "GT",
    "r",
    "JJt",
    "Z",
    "Y",
    "M",
    "ee_p",
    "ee_R",
    "target_p",
    "target_R",
)


def _pair(include_target: bool, robot: str = "paper"):
    ch = ChainModel(packaged_robot(robot))
    mom = MomentumModel(ch, include_target=include_target)
    rate = np.random.default_rng(3).uniform(0.3, 1.0, ch.n)  # per joint, so W is not a multiple of I
    return ChainEvaluator(ch, mom, rate), CompiledChainEvaluator(ch, mom, rate)


def _states(ev, seed, n):
    """Random states with sigma_min(J) > 0.05 (no damping branch), each with a unit direction u."""
    rng = np.random.default_rng(seed)
    out = []
    while len(out) < n:
        th = rng.uniform(-2.5, 2.5, ev.n)
        bp, bR = rng.uniform(-2.0, 2.0, 3), so3_exp(rng.normal(size=3))
        if np.linalg.svd(ev.state(bp, bR, th).J, compute_uv=False)[-1] > 0.05:
            u = rng.normal(size=6)
            out.append((bp, bR, th, u / np.linalg.norm(u)))
    return out


def _close(a, b, rtol):
    return np.abs(a - b).max() <= rtol * max(np.abs(b).max(), 1e-300)


@pytest.mark.parametrize("robot", ROBOT_NAMES)
@pytest.mark.parametrize("include_target", [True, False])
def test_compiled_state_equals_the_numpy_state(include_target, robot):
    ref, fast = _pair(include_target, robot)
    for bp, bR, th, _ in _states(ref, 11 + include_target, 12):
        a, b = ref.state(bp, bR, th), fast.state(bp, bR, th)
        assert isinstance(b, CompiledChainState)
        ref.manipulability(a)
        for name in ARRAYS:
            rtol = STATE_RTOL if name not in ("Z", "Y", "M") else DERIVED_RTOL
            assert _close(getattr(b, name), getattr(a, name), rtol), name
        assert abs(fast.index_w_of(b) / ref.index_w(a.M) - 1) <= DERIVED_RTOL
        lam_a = ref.sigma_min_sq(a.JJt)
        assert abs(fast.sigma_min_sq_of(b) - lam_a) <= 1e-14 * np.linalg.eigvalsh(a.JJt)[-1]
        Hb_a, Hm_a = ref.momentum_matrices(a)
        Hb_b, Hm_b = fast.momentum_matrices(b)
        assert _close(Hb_b, Hb_a, STATE_RTOL) and _close(Hm_b, Hm_a, STATE_RTOL)


@pytest.mark.parametrize("robot", ROBOT_NAMES)
@pytest.mark.parametrize("index", ["mw", "ms"])
def test_compiled_gradient_equals_the_numpy_gradient(index, robot):
    ref, fast = _pair(True, robot)
    for bp, bR, th, u in _states(ref, 13, 12):
        a, b = ref.state(bp, bR, th), fast.state(bp, bR, th)
        uu = u if index == "ms" else None
        m_a, gx_a, gt_a = ref.gradient(a, index, uu)
        m_b, gx_b, gt_b = fast.gradient(b, index, uu)
        assert abs(m_b / m_a - 1) <= DERIVED_RTOL
        assert _close(gt_b, gt_a, DERIVED_RTOL)
        assert np.abs(gx_b - gx_a).max() <= DERIVED_RTOL * np.abs(gt_a).max()
        if index == "mw":
            assert not np.any(gx_b)  # exactly zero on both paths (rigid motions keep det M)
        _, rg_a = ref.rate_gradient(a, index, uu)
        _, rg_b = fast.rate_gradient(b, index, uu)
        assert _close(rg_b, rg_a, DERIVED_RTOL)


@pytest.mark.parametrize(("pose", "frame"), [("full", "inertial"), ("position", "inertial"), ("full", "base")])
def test_compiled_task_terms_equal_the_numpy_task_terms(pose, frame):
    """TaskModel.terms on both evaluators (the compiled one in one call, terms_state): e, rhs, J,
    M, indices, gradient, H_bc, H_mc, sigma_min, damping; references up to pi rad away, so every
    branch of the rotation log is taken."""
    ch = ChainModel(paper_robot())
    rng = np.random.default_rng(17)
    for index in ("mw", "ms"):
        ref = TaskModel(ch, ControllerSettings(index=index, evaluator="numpy"), pose=pose, frame=frame)
        fast = TaskModel(ch, ControllerSettings(index=index, evaluator="compiled"), pose=pose, frame=frame)
        for bp, bR, th, _ in _states(ref.eval, 19, 8):
            tgt = ref.eval.state(bp, bR, th)
            ref_p = tgt.target_p + rng.normal(scale=0.05, size=3)
            ref_R = so3_exp(rng.normal(size=3) * rng.choice([1e-9, 0.1, 1.0, 3.1]) / np.sqrt(3)) @ tgt.target_R
            tw = rng.normal(scale=0.05, size=6)
            a, b = ref.terms(bp, bR, th, ref_p, ref_R, tw), fast.terms(bp, bR, th, ref_p, ref_R, tw)
            for name in ("J", "G", "e", "rhs", "M", "grad", "Hb", "Hm"):
                assert _close(getattr(b, name), getattr(a, name), DERIVED_RTOL), (index, name)
            for name in ("mw", "ms", "m"):
                assert abs(getattr(b, name) / getattr(a, name) - 1) <= DERIVED_RTOL, (index, name)
            assert abs(b.sigma_min - a.sigma_min) <= 2e-13 and b.damping == a.damping == 0.0


@pytest.mark.parametrize("robot", ROBOT_NAMES)
def test_chain_maps_are_the_states_own_bit_for_bit(robot):
    """The kinematic plant's model pass: K and S_tot at a batch of joint vectors, the base at the
    origin, are the full state's own, to the last bit (the plant's runs stay those of state()); and
    the same pass with the base moved (the servo model's) gives the state's Xi, H, K and S_tot."""
    _, fast = _pair(True, robot)
    thetas = np.array([th for _, _, th, _ in _states(fast, 5, 6)])
    maps = fast.base_maps(thetas)
    assert maps is not None
    for K, S_tot, th in zip(*maps, thetas):
        st = fast.state(np.zeros(3), np.eye(3), th)
        assert np.array_equal(K, st.K) and np.array_equal(S_tot, st.S[-1])
    # the same pass anywhere (the servo model's differences): Xi and H too, the base moved and turned
    base_p, base_R = np.array([0.3, -1.2, 0.7]), so3_exp(np.array([0.4, -0.9, 1.3]))
    full = fast.maps(base_p, base_R, thetas)
    assert full is not None
    for X, Xi, H, K, S_tot, th in zip(*full, thetas):
        st = fast.state(base_p, base_R, th)
        assert np.array_equal(X, st.frames) and np.array_equal(Xi, st.Xi) and np.array_equal(H, st.H)
        assert np.array_equal(K, st.K) and np.array_equal(S_tot, st.S[-1])
        # the state the geometry looks ahead with: those, and the end effectors and target they place
        ks = fast.kinematic_state(base_p, base_R, th)
        for name in ("frames", "ee_p", "ee_R", "target_p", "target_R", "Xi", "H", "K"):
            assert np.array_equal(getattr(ks, name), getattr(st, name)), name


def test_a_degenerate_state_is_the_numpy_paths_to_answer():
    """A base rotation of zeros puts every body at one point: the system inertia is singular, the
    compiled factorisation fails and the numpy path answers, with its own error."""
    ref, fast = _pair(True)
    args = (np.zeros(3), np.zeros((3, 3)), np.zeros(ref.n))
    with pytest.raises(np.linalg.LinAlgError) as e_ref:
        ref.state(*args)
    with pytest.raises(np.linalg.LinAlgError) as e_fast:
        fast.state(*args)
    assert str(e_fast.value) == str(e_ref.value)
    assert fast.maps(args[0], args[1], args[2][None]) is None  # the batched pass reports it
    with pytest.raises(np.linalg.LinAlgError) as e_kin:
        fast.kinematic_state(*args)  # and hands it to the full state, which the numpy path answers
    assert str(e_kin.value) == str(e_ref.value)
    u = np.eye(6)[0]
    with pytest.raises(np.linalg.LinAlgError) as e_terms:
        fast.terms_state(*args, np.zeros(3), np.eye(3), False, np.zeros(6), 1.0, u, "ms", True)
    assert str(e_terms.value) == str(e_ref.value)
