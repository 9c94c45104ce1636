"""The compiled evaluator's pose error (the closure error of every relaxed step) is the numpy evaluator's,
bit for bit: its rotation vectors are written by a kernel (rotation_vectors_into) that makes the same
scalar operations in the same order as evaluator._rotation_vector_rows, without the Python lists. Not a
tolerance: a difference is a bug. The rotations cover every branch of Shepperd's choice (the scalar part
largest, each of the three vector parts largest, and the sign flip), angles from 1e-9 rad to pi, the
identity, and the nearly orthonormal products a state's R_des R_ee^T is.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from mjspace.model.compiled_evaluator import CompiledChainEvaluator, rotation_vectors_into
from mjspace.model.evaluator import ChainEvaluator, _rotation_vector_rows
from mjspace.model.kinematics import ChainModel
from mjspace.model.lie import so3_exp
from mjspace.model.momentum import MomentumModel
from mjspace.robot.description import ROBOT_NAMES, packaged_robot


def _rotations(rng: np.random.Generator, k: int, N: int) -> np.ndarray:
    scale = (1e-9, 1e-6, 1e-3, 0.1, 1.0, 3.0, math.pi)[k % 7]
    R = np.array([so3_exp(rng.normal(size=3) * scale) for _ in range(N)])
    if k % 5 == 0:  # a half turn about a random axis: a vector part is the largest
        v = rng.normal(size=3)
        R[0] = so3_exp(v * math.pi / np.linalg.norm(v))
    if k % 11 == 0:  # a half turn about each coordinate axis in turn
        R[-1] = so3_exp(np.eye(3)[k % 3] * math.pi)
    if k % 13 == 0:
        R = R + rng.normal(size=R.shape) * 1e-7  # not quite orthonormal, as a product of two measured attitudes
    if k % 17 == 0:
        R[0] = np.eye(3)
    return np.ascontiguousarray(R)


@pytest.mark.parametrize("N", [1, 2, 3])
def test_the_rotation_vector_kernel_is_the_python_rows_bit_for_bit(N):
    rng = np.random.default_rng(N)
    branches = set()
    for k in range(3000):
        R = _rotations(rng, k, N)
        want = np.zeros((N, 6))
        want[:, 3:] = _rotation_vector_rows(R.tolist())
        got = np.zeros((N, 6))
        rotation_vectors_into(R, got)
        assert got.tobytes() == want.tobytes(), (k, R)
        for a in R:
            tr = a[0, 0] + a[1, 1] + a[2, 2]
            branches.add("w" if tr >= a.diagonal().max() else "xyz"[int(np.argmax(a.diagonal()))])
    assert branches == {"w", "x", "y", "z"}  # every branch of Shepperd's choice was taken


@pytest.mark.parametrize("name", ROBOT_NAMES)
def test_the_compiled_pose_error_is_the_numpy_one_bit_for_bit(name):
    ch = ChainModel(packaged_robot(name))
    mom = MomentumModel(ch)
    fast, slow = CompiledChainEvaluator(ch, mom, 0.5), ChainEvaluator(ch, mom, 0.5)
    rng = np.random.default_rng(7)
    for k in range(200):
        st = fast.state(rng.uniform(-1, 1, 3), so3_exp(rng.normal(size=3)), rng.uniform(-1.5, 1.5, fast.n))
        p = st.target_p + rng.normal(size=3) * 0.1
        R = so3_exp(rng.normal(size=3) * (0.05 if k % 2 else 3.0))
        p_des, R_des = fast.desired_ee(p, R)
        got, want = fast.pose_error(st, p_des, R_des), slow.pose_error(st, p_des, R_des)
        assert got.shape == want.shape and got.tobytes() == want.tobytes(), k
