"""``/tf`` as the model's kinematic tree: each body under its parent body, each named site under its body.

MuJoCo gives world poses (xpos, xquat); a frame's pose in its parent is
``p = R_parent^T (x_child - x_parent)``, ``q = conj(q_parent) q_child``. Bodies whose parent
is MuJoCo's world body (the free base, the free target) hang under ``world``. Sites have
constant poses in their bodies (site_pos, site_quat).

The arithmetic is one compiled kernel (numba, about 3 us per step for 16 bodies instead of
about 25 us for the dozen numpy calls of the same sums). It keeps the operations and their
order of the numpy form it replaced, ``(q_a q_b^T).ravel() @ S.T`` with the structure matrices
below (BLAS sums each output over k = 0..15 in order, zero terms included) and
``einsum('nba,nb->na', R, d)``, so the /tf bytes did not change; the tests hold the kernel
to that numpy form bit for bit.

The message is written by ``tf_encoder.TfEncoder`` straight to the Protobuf wire format:
filling the SDK's typed ``foxglove.FrameTransforms`` costs about 185 us per step for this
model's 22 frames (measured), the encoder about a hundredth of that.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from .scene import body_names, site_frames

__all__ = ["TfTree", "CONJ_MUL", "ROT"]


def _hamilton(a, b) -> list:
    """a * b for quaternions [w, x, y, z] (scalars or arrays)."""
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return [
        aw * bw - ax * bx - ay * by - az * bz,
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
    ]


def _structure() -> tuple[np.ndarray, np.ndarray]:
    """Bilinear forms as (out, 16) matrices over the outer product a_i b_j (k = 4 i + j) of two
    quaternions: conj(a) * b (4 rows), and the rotation matrix of a, R(a)_kl = (a e_l conj(a))_k
    (9 rows, row-major, a = b). Every entry is 0 or +-1."""
    e = np.eye(4)
    conj = np.array([1.0, -1.0, -1.0, -1.0])
    cm = np.zeros((4, 4, 4))
    rot = np.zeros((3, 3, 4, 4))
    for i in range(4):
        for j in range(4):
            cm[:, i, j] = _hamilton(e[i] * conj, e[j])
            for col in range(3):
                v = np.zeros(4)
                v[1 + col] = 1.0
                rot[:, col, i, j] = _hamilton(_hamilton(e[i], v), e[j] * conj)[1:]
    return cm.reshape(4, 16), rot.reshape(9, 16)


CONJ_MUL, ROT = _structure()


@njit(cache=True, error_model="numpy")
def _relative_poses(
    xpos: np.ndarray,
    xquat: np.ndarray,
    parent: np.ndarray,
    rot: np.ndarray,
    conj_mul: np.ndarray,
    pos: np.ndarray,
    quat: np.ndarray,
) -> None:  # pragma: no cover - compiled
    """Fill pos (n, 3) and quat (n, 4) with bodies 1..n's poses in their parents (parent[i] of
    body i + 1; 0: MuJoCo's world body, the world pose as it is)."""
    rmat = np.empty(9)
    for i in range(parent.shape[0]):
        p, c = parent[i], i + 1
        if p == 0:
            for a in range(3):
                pos[i, a] = xpos[c, a]
            for a in range(4):
                quat[i, a] = xquat[c, a]
            continue
        for r in range(9):  # R(q_p), row-major
            acc = 0.0
            for k in range(16):
                acc += (xquat[p, k // 4] * xquat[p, k % 4]) * rot[r, k]
            rmat[r] = acc
        for a in range(3):  # R^T (x_c - x_p): sum over b of R[b, a] d[b], b in order
            acc = 0.0
            for b in range(3):
                acc += rmat[3 * b + a] * (xpos[c, b] - xpos[p, b])
            pos[i, a] = acc
        for r in range(4):  # conj(q_p) q_c
            acc = 0.0
            for k in range(16):
                acc += (xquat[p, k // 4] * xquat[c, k % 4]) * conj_mul[r, k]
            quat[i, r] = acc


class TfTree:
    """Frames of ``/tf`` for a MuJoCo model and their parent-relative poses at a state.

    frames: (parent, child) names, bodies 1..nbody-1 in model order, then named sites.
    """

    def __init__(self, model, include_sites: bool = True):
        names = body_names(model)
        parent = np.asarray(model.body_parentid, dtype=np.int64)
        self.nbody = int(model.nbody)
        self.parent = parent
        self._par = np.ascontiguousarray(parent[1:])  # each body's parent, bodies 1..
        self.frames = [(names[int(parent[i])] if parent[i] != 0 else "world", names[i]) for i in range(1, model.nbody)]
        sites = site_frames(model) if include_sites else []
        self.frames += [(names[bid], name) for name, bid, _p, _q in sites]
        self.site_pos = np.array([s[2] for s in sites]).reshape(-1, 3)
        self.site_quat = np.array([s[3] for s in sites]).reshape(-1, 4)

    def body_poses(
        self, xpos: np.ndarray, xquat: np.ndarray, out: tuple[np.ndarray, np.ndarray] | None = None
    ) -> tuple[np.ndarray, np.ndarray]:
        """Poses of bodies 1.. in their parents: (nbody-1, 3) [m] and (nbody-1, 4) [w, x, y, z].

        xpos (nbody, 3), xquat (nbody, 4): MuJoCo's world poses. out: C-contiguous float64
        arrays of those shapes to fill (the MCAP recorder passes its encoder's), else new ones.
        """
        n = self.nbody - 1
        xpos = np.ascontiguousarray(xpos, dtype=np.float64)
        xquat = np.ascontiguousarray(xquat, dtype=np.float64)
        pos, quat = out if out is not None else (np.empty((n, 3)), np.empty((n, 4)))
        # the kernel checks no bounds: wrong shapes would write past the arrays
        if xpos.shape != (n + 1, 3) or xquat.shape != (n + 1, 4) or pos.shape != (n, 3) or quat.shape != (n, 4):
            raise ValueError(
                f"body poses: world poses {xpos.shape}, {xquat.shape}, out {pos.shape}, {quat.shape}; "
                f"want ({n + 1}, 3), ({n + 1}, 4), out ({n}, 3), ({n}, 4)"
            )
        _relative_poses(xpos, xquat, self._par, ROT, CONJ_MUL, pos, quat)
        return pos, quat
