"""Rotations and rigid transforms, batched over leading axes.

Conventions (stated once for the whole package):
- Quaternions are scalar first, [w, x, y, z] (MuJoCo's order); Rerun's xyzw appears only
  in the Rerun recorder.
- A rotation matrix R maps body-frame coordinates to inertial-frame coordinates.
- Angular velocities are inertial-frame vectors unless a name says otherwise.
- Homogeneous transforms are 4x4, T = [[R, p], [0, 1]].

One quaternion, one matrix or one rotation vector takes a path on Python floats (the loop calls
these on single states every step, where numpy's per-call overhead is most of the cost): the
same operations in the same order, so bit for bit the batched result (numpy's float64 +, -,
*, / and sqrt are correctly rounded like Python's, its 3- and 4-term sums and norms add left
to right; sin, cos, arctan2 and matrix products stay numpy's; tests/model/test_lie_single.py).
"""

from __future__ import annotations

import math

import numpy as np

from ..errors import QuaternionError

__all__ = [
    "skew",
    "cross3",
    "cross_rows",
    "rot_x",
    "rot_z",
    "quat_to_mat",
    "mat_to_quat",
    "check_unit_quat",
    "so3_exp",
    "so3_exp_one",
    "so3_log",
    "rotation_error",
    "quat_rate_matrix",
    "make_transform",
    "invert_transform",
]

UNIT_QUAT_TOL = 1e-6  # |1 - |q|| allowed before a quaternion is refused


def skew(v: np.ndarray) -> np.ndarray:
    """[v]x for v of shape (..., 3): skew(a) @ b == cross(a, b)."""
    v = np.asarray(v, dtype=float)
    out = np.zeros(v.shape[:-1] + (3, 3))
    out[..., 0, 1] = -v[..., 2]
    out[..., 0, 2] = v[..., 1]
    out[..., 1, 0] = v[..., 2]
    out[..., 1, 2] = -v[..., 0]
    out[..., 2, 0] = -v[..., 1]
    out[..., 2, 1] = v[..., 0]
    return out


def cross3(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """np.cross of two 3-vectors on Python floats: its products and differences in its order,
    so bit for bit its result, without its per-call overhead (about 20 us)."""
    a0, a1, a2 = np.asarray(a, dtype=float).tolist()
    b0, b1, b2 = np.asarray(b, dtype=float).tolist()
    return np.array([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0])


def cross_rows(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a x b over the last axis, broadcast (rows (B, 3) with rows, or one vector with rows), bit for
    bit np.cross(a, b): its products and differences (a1 b2 - a2 b1, ...) without its axis handling,
    most of its cost at these sizes (measured: 56 -> 4 us for one vector with 30 rows)."""
    a0, a1, a2 = a[..., 0], a[..., 1], a[..., 2]
    b0, b1, b2 = b[..., 0], b[..., 1], b[..., 2]
    out = np.empty(np.broadcast_shapes(a.shape, b.shape))
    out[..., 0] = a1 * b2 - a2 * b1
    out[..., 1] = a2 * b0 - a0 * b2
    out[..., 2] = a0 * b1 - a1 * b0
    return out


def rot_x(a: float) -> np.ndarray:
    """Rotation about x by a [rad]."""
    c, s = np.cos(a), np.sin(a)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def rot_z(a: float) -> np.ndarray:
    """Rotation about z by a [rad]."""
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def check_unit_quat(q: np.ndarray, name: str = "quaternion") -> np.ndarray:
    """Return q as a float array, or raise QuaternionError if it is not a finite unit quaternion."""
    q = np.asarray(q, dtype=float)
    if q.shape[-1] != 4:
        raise QuaternionError(f"{name}: expected 4 components [w, x, y, z], got shape {q.shape}")
    if not np.all(np.isfinite(q)):
        raise QuaternionError(f"{name}: not finite: {q}")
    n = np.linalg.norm(q, axis=-1)
    if np.any(np.abs(n - 1.0) > UNIT_QUAT_TOL):
        raise QuaternionError(
            f"{name}: norm {n} is not 1 (valid: unit quaternions [w, x, y, z], |1-|q|| <= {UNIT_QUAT_TOL})"
        )
    return q


def quat_to_mat(q: np.ndarray) -> np.ndarray:
    """Rotation matrix of a unit quaternion [w, x, y, z], batched over leading axes."""
    q = np.asarray(q, dtype=float)
    if q.shape == (4,):  # one quaternion: the same operations on Python floats (module docstring)
        w, x, y, z = q.tolist()
        return np.array(
            [
                [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
            ]
        )
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    R = np.empty(q.shape[:-1] + (3, 3))
    R[..., 0, 0] = 1 - 2 * (y * y + z * z)
    R[..., 0, 1] = 2 * (x * y - w * z)
    R[..., 0, 2] = 2 * (x * z + w * y)
    R[..., 1, 0] = 2 * (x * y + w * z)
    R[..., 1, 1] = 1 - 2 * (x * x + z * z)
    R[..., 1, 2] = 2 * (y * z - w * x)
    R[..., 2, 0] = 2 * (x * z - w * y)
    R[..., 2, 1] = 2 * (y * z + w * x)
    R[..., 2, 2] = 1 - 2 * (x * x + y * y)
    return R


def so3_exp(w: np.ndarray) -> np.ndarray:
    """exp([w]x): rotation by |w| [rad] about w/|w|, batched (Rodrigues)."""
    w = np.asarray(w, dtype=float)
    if w.shape == (3,):
        return so3_exp_one(*w.tolist())
    th = np.linalg.norm(w, axis=-1)[..., None, None]
    K = skew(w)
    small = th < 1e-8
    th_safe = np.where(small, 1.0, th)
    a = np.where(small, 1.0 - th**2 / 6.0, np.sin(th_safe) / th_safe)
    b = np.where(small, 0.5 - th**2 / 24.0, (1.0 - np.cos(th_safe)) / th_safe**2)
    return np.eye(3) + a * K + b * (K @ K)


def so3_exp_one(w0: float, w1: float, w2: float) -> np.ndarray:
    """so3_exp of one rotation vector [rad] given as three floats, bit for bit the batched result:
    its norm, branch and coefficients on Python floats (module docstring), sin, cos and the
    matrix products by numpy as there."""
    th = math.sqrt(w0 * w0 + w1 * w1 + w2 * w2)
    K = np.array([[0.0, -w2, w1], [w2, 0.0, -w0], [-w1, w0, 0.0]])
    if th < 1e-8:
        a, b = 1.0 - th * th / 6.0, 0.5 - th * th / 24.0
    else:
        a, b = np.sin(th) / th, (1.0 - np.cos(th)) / (th * th)
    return np.eye(3) + a * K + b * (K @ K)


def so3_log(R: np.ndarray) -> np.ndarray:
    """Rotation vector w with exp([w]x) = R, |w| <= pi, batched over leading axes.

    Goes through the unit quaternion (Shepperd), w = 2 atan2(|v|, eta) v / |v|, which is
    accurate to round-off at every angle, pi included (acos-based formulas lose digits
    near 0 and pi).
    """
    R = np.asarray(R, dtype=float)
    one = _mat_to_quat_one(R) if R.shape == (3, 3) else None
    if one is not None:  # one matrix: the same operations on Python floats (module docstring)
        eta, x, y, z = one
        s1 = math.sqrt(x * x + y * y + z * z)
        k1 = 2.0 / max(eta, 1e-300) if s1 < 1e-12 else float(2.0 * np.arctan2(s1, eta)) / s1
        return np.array([k1 * x, k1 * y, k1 * z])
    q = mat_to_quat(R)
    v = q[..., 1:]
    s = np.linalg.norm(v, axis=-1)
    th = 2.0 * np.arctan2(s, q[..., 0])
    small = s < 1e-12
    k = np.where(small, 2.0 / np.maximum(q[..., 0], 1e-300), th / np.where(small, 1.0, s))
    return k[..., None] * v


def mat_to_quat(R: np.ndarray) -> np.ndarray:
    """Unit quaternions [w, x, y, z] (w >= 0) of rotation matrices (..., 3, 3), vectorised Shepperd."""
    R = np.asarray(R, dtype=float)
    one = _mat_to_quat_one(R) if R.shape == (3, 3) else None
    if one is not None:
        return np.array(one)
    shape = R.shape[:-2]
    R = R.reshape(-1, 3, 3)
    m = R.shape[0]
    d = np.stack([R[:, 0, 0], R[:, 1, 1], R[:, 2, 2]], axis=1)
    tr = d.sum(axis=1)
    # Candidate 4 q_i^2 for i = w, x, y, z; pick the largest for numerical safety.
    cand = np.stack([1 + tr, 1 + 2 * d[:, 0] - tr, 1 + 2 * d[:, 1] - tr, 1 + 2 * d[:, 2] - tr], axis=1)
    i = np.argmax(cand, axis=1)
    q = np.empty((m, 4))
    r = np.sqrt(np.maximum(cand[np.arange(m), i], 1e-300))  # = 2 |q_i|
    a21, a12 = R[:, 2, 1], R[:, 1, 2]
    a02, a20 = R[:, 0, 2], R[:, 2, 0]
    a10, a01 = R[:, 1, 0], R[:, 0, 1]
    # i == 0 (w largest)
    qw = np.stack([0.5 * r, (a21 - a12) / (2 * r), (a02 - a20) / (2 * r), (a10 - a01) / (2 * r)], axis=1)
    qx = np.stack([(a21 - a12) / (2 * r), 0.5 * r, (a01 + a10) / (2 * r), (a02 + a20) / (2 * r)], axis=1)
    qy = np.stack([(a02 - a20) / (2 * r), (a01 + a10) / (2 * r), 0.5 * r, (a12 + a21) / (2 * r)], axis=1)
    qz = np.stack([(a10 - a01) / (2 * r), (a02 + a20) / (2 * r), (a12 + a21) / (2 * r), 0.5 * r], axis=1)
    q = np.choose(i[:, None], [qw, qx, qy, qz])
    q = np.where(q[:, :1] < 0, -q, q)
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    return q.reshape(shape + (4,))


def _mat_to_quat_one(R: np.ndarray) -> tuple[float, float, float, float] | None:
    """mat_to_quat of one (3, 3) matrix on Python floats, bit for bit the batched result (module
    docstring); None if an entry is not finite (the batched path then says what numpy says)."""
    (a00, a01, a02), (a10, a11, a12), (a20, a21, a22) = R.tolist()
    tr = a00 + a11 + a22
    if not math.isfinite(tr + a01 + a02 + a10 + a12 + a20 + a21):
        return None
    cand = (1 + tr, 1 + 2 * a00 - tr, 1 + 2 * a11 - tr, 1 + 2 * a22 - tr)
    i = max(range(4), key=cand.__getitem__)  # the first largest, as np.argmax
    r = math.sqrt(max(cand[i], 1e-300))
    r2 = 2 * r
    if i == 0:
        q = (0.5 * r, (a21 - a12) / r2, (a02 - a20) / r2, (a10 - a01) / r2)
    elif i == 1:
        q = ((a21 - a12) / r2, 0.5 * r, (a01 + a10) / r2, (a02 + a20) / r2)
    elif i == 2:
        q = ((a02 - a20) / r2, (a01 + a10) / r2, 0.5 * r, (a12 + a21) / r2)
    else:
        q = ((a10 - a01) / r2, (a02 + a20) / r2, (a12 + a21) / r2, 0.5 * r)
    w, x, y, z = (-c for c in q) if q[0] < 0 else q
    n = math.sqrt(w * w + x * x + y * y + z * z)
    return w / n, x / n, y / n, z / n


def rotation_error(R_des: np.ndarray, R: np.ndarray) -> np.ndarray:
    """Orientation error as the inertial-frame rotation vector of R_des R^T [rad].

    This is the rotation that carries the actual attitude R onto R_des, so an angular
    velocity along it reduces the error (the paper's Eq. 17 leaves this part undefined).
    """
    return so3_log(R_des @ R.T)


def quat_rate_matrix(q: np.ndarray) -> np.ndarray:
    """Q(q) with qdot = 1/2 Q(q) w for q = [eta, e] and w in the INERTIAL frame.

    Q = [[-e^T], [eta I - [e]x]]. The paper's Sec. 3.3 prints "eta I - q q^T": a skew
    matrix is meant; tests check this against finite differences.
    """
    q = np.asarray(q, dtype=float)
    eta, e = q[0], q[1:]
    return np.vstack([-e[None, :], eta * np.eye(3) - skew(e)])


def make_transform(R: np.ndarray, p: np.ndarray) -> np.ndarray:
    """4x4 homogeneous transform from rotation R and translation p [m]."""
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = p
    return T


def invert_transform(T: np.ndarray) -> np.ndarray:
    """Inverse of a rigid 4x4 transform."""
    R, p = T[:3, :3], T[:3, 3]
    return make_transform(R.T, -R.T @ p)
