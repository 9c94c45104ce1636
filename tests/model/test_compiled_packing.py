"""The packed kernels (compiled_packing) against the kernels they pack: every array, read back from
the one buffer through Packing (and through a compiled state's views, made when first read), is bit
for bit the array the unpacked kernel returns. No tolerance: the packing copies, it computes nothing."""

from __future__ import annotations

import numpy as np
import pytest

from mjspace.model import compiled_kernels, compiled_terms
from mjspace.model.compiled_evaluator import CompiledChainEvaluator, CompiledChainState
from mjspace.model.compiled_packing import ALIGN, STATE_ARRAYS, TERMS_ARRAYS
from mjspace.model.kinematics import ChainModel
from mjspace.model.lie import so3_exp
from mjspace.model.momentum import MomentumModel
from mjspace.robot.description import ROBOT_NAMES, packaged_robot

# ChainState's names of the views of the frames and of T6, as ChainEvaluator.state takes them
DERIVED = ("ee_p", "ee_R", "target_p", "target_R", "Te")


def _evaluator(robot: str) -> CompiledChainEvaluator:
    ch = ChainModel(packaged_robot(robot))
    return CompiledChainEvaluator(ch, MomentumModel(ch), np.random.default_rng(2).uniform(0.3, 1.0, ch.n))


def _states(ev: CompiledChainEvaluator, seed: int, k: int):
    rng = np.random.default_rng(seed)
    for _ in range(k):
        yield rng.uniform(-2.0, 2.0, 3), so3_exp(rng.normal(size=3)), rng.uniform(-2.5, 2.5, ev.n)


@pytest.mark.parametrize("robot", ROBOT_NAMES)
def test_a_packed_state_is_the_kernels_state_bit_for_bit(robot):
    ev = _evaluator(robot)
    for bp, bR, th in _states(ev, 7, 6):
        ref = compiled_kernels.chain_state(bp, bR, th, ev.consts(), ev.w_diag, ev.ns)
        st = ev.state(bp, bR, th)
        assert isinstance(st, CompiledChainState)
        assert st._buf.size == ev.packing.state_size
        for name, a in zip(STATE_ARRAYS, ref[:16]):
            b = getattr(st, name)
            assert b.shape == a.shape and np.array_equal(b, a, equal_nan=True), name
            assert b.flags.c_contiguous and (b.ctypes.data - st._buf.ctypes.data) % (8 * ALIGN) == 0, name
        assert (st.mw, st.lam_min) == (ref[16], ref[17])
        X, T6, ns, N = ref[0], ref[7], ev.ns, ev.N
        want = (X[:, ns - 2, :3, 3], X[:, ns - 2, :3, :3], X[0, ns - 1, :3, 3], X[0, ns - 1, :3, :3], T6[:N])
        for name, a in zip(DERIVED, want):
            assert np.array_equal(getattr(st, name), a), name
        with pytest.raises(AttributeError):
            st.no_such_array  # noqa: B018 - only the packed arrays are made on demand


@pytest.mark.parametrize("robot", ROBOT_NAMES)
@pytest.mark.parametrize("free_rotation", [False, True])
def test_packed_terms_are_the_kernels_terms_bit_for_bit(robot, free_rotation):
    ev = _evaluator(robot)
    rng = np.random.default_rng(9)
    for bp, bR, th in _states(ev, 8, 4):
        ref_p, ref_R = rng.normal(size=3), so3_exp(rng.normal(size=3))
        tw, u = rng.normal(size=6), np.eye(6)[1]
        R_in = np.eye(3) if free_rotation else ref_R
        ref = compiled_terms.chain_terms(
            bp, bR, th, ev.consts(), ev._grasp_R, ev.w_diag, ev._w2, ev._arm_of, ev.ns,
            ref_p, R_in, free_rotation, tw, 40.0, u, True, True,
        )  # fmt: skip
        st, R_goal, e, rhs, ms, Hb, Hm, grad = ev.terms_state(
            bp, bR, th, ref_p, ref_R, free_rotation, tw, 40.0, u, "ms", True
        )
        assert st._buf.size == ev.packing.terms_size
        for name, a in zip(STATE_ARRAYS, ref[:16]):
            assert np.array_equal(getattr(st, name), a, equal_nan=True), name
        want = dict(zip(TERMS_ARRAYS, (ref[20], ref[21], ref[23], ref[24], ref[3].T)))
        for name, b in zip(TERMS_ARRAYS, (e, rhs, Hb, grad, Hm)):
            assert np.array_equal(b, want[name]), name
        assert np.array_equal(R_goal, ref[19]) and ms == ref[22]
