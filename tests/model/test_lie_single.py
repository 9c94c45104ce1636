"""The single-state paths of mjspace.model.lie (Python floats) against the batched numpy paths.

Bit for bit, not to a tolerance: the loop's runs must not change by a single bit when a state
takes the single path (the paper robot's runs are compared the same way). The batched path is
forced by giving one state with a leading axis of length 1."""

from __future__ import annotations

import numpy as np
import pytest

from mjspace.model import lie


def _same(a: np.ndarray, b: np.ndarray) -> bool:
    a, b = np.asarray(a), np.asarray(b)
    return a.dtype == b.dtype and a.shape == b.shape and a.tobytes() == b.tobytes()


def _rotations(rng: np.random.Generator, n: int) -> np.ndarray:
    """Uniform rotations, and some near pi about each axis (each branch of Shepperd's method),
    near the identity (the small-angle branches), and the loop's near-identity products."""
    q = rng.standard_normal((n, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    R = [lie.quat_to_mat(q)]
    for axis in np.eye(3):
        ang = np.pi - rng.uniform(0.0, 1e-3, n // 10)
        R.append(lie.so3_exp(ang[:, None] * (axis + 1e-3 * rng.standard_normal((n // 10, 3)))))
    for scale in (1e-14, 1e-10, 1e-6, 1e-3):
        R.append(lie.so3_exp(scale * rng.standard_normal((n // 10, 3))))
    R.append(np.eye(3)[None])
    Rs = np.concatenate(R)
    return Rs @ np.swapaxes(lie.so3_exp(1e-7 * rng.standard_normal((len(Rs), 3))), -1, -2)


def test_single_paths_equal_the_batched_ones_bit_for_bit():
    rng = np.random.default_rng(18)
    Rs = _rotations(rng, 4000)
    branches = set()
    for R in Rs:
        batched_q = lie.mat_to_quat(R[None])[0]
        assert _same(lie.mat_to_quat(R), batched_q)
        assert _same(lie.so3_log(R), lie.so3_log(R[None])[0])
        assert _same(lie.quat_to_mat(batched_q), lie.quat_to_mat(batched_q[None])[0])
        d = np.diag(R)
        branches.add(int(np.argmax([1 + d.sum(), *(1 + 2 * d - d.sum())])))
    assert branches == {0, 1, 2, 3}  # every branch of Shepperd's method was taken
    # rotation vectors: large, moderate, tiny (below and above so3_exp's 1e-8 switch), zero
    small = [s * rng.standard_normal((300, 3)) for s in (1e-3, 1e-8, 1e-9)]
    ws = np.concatenate([rng.uniform(-4, 4, (2000, 3)), *small, np.zeros((1, 3))])
    for w in ws:
        assert _same(lie.so3_exp(w), lie.so3_exp(w[None])[0])
        assert _same(lie.so3_exp_one(*w.tolist()), lie.so3_exp(w[None])[0])
    for a, b in rng.standard_normal((1000, 2, 3)) * rng.choice([1e-9, 1.0, 1e9], (1000, 2, 1)):
        assert _same(lie.cross3(a, b), np.cross(a, b))
    # quat_to_mat of arbitrary 4-vectors (it does not normalise)
    for q in rng.standard_normal((1000, 4)):
        assert _same(lie.quat_to_mat(q), lie.quat_to_mat(q[None])[0])


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_a_non_finite_matrix_gets_the_batched_answer(bad):
    R = lie.rot_z(0.3) @ lie.rot_x(1.1)
    R[1, 2] = bad
    with np.errstate(invalid="ignore"):
        for f in (lie.mat_to_quat, lie.so3_log):
            assert _same(f(R), f(R[None])[0])


def test_row_cross_product_is_numpys_bit_for_bit():
    """lie.cross_rows (the judge's batches, the geometry's drifts: np.cross's products without its axis
    handling) against np.cross on rows of mixed magnitudes and signs, zeros and non-finite entries
    included, a strided input, and one vector against rows."""
    rng = np.random.default_rng(4)
    a = rng.normal(size=(500, 3)) * 10.0 ** rng.integers(-12, 12, (500, 3))
    b = rng.normal(size=(500, 3)) * 10.0 ** rng.integers(-12, 12, (500, 3))
    a[:20] = 0.0
    a[20:30, 1] = -0.0
    b[30:40, 2] = np.inf
    a[40:50, 0] = np.nan
    with np.errstate(invalid="ignore"):
        assert _same(lie.cross_rows(a, b), np.cross(a, b))
        assert _same(lie.cross_rows(a[:, :3], b[::-1]), np.cross(a, b[::-1]))  # a strided input
        for w in a[50:60]:
            assert _same(lie.cross_rows(w, b), np.cross(w, b))
