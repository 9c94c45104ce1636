"""``/tf`` as the model's kinematic tree: each body under its parent body, each named site under its body.

MuJoCo gives world poses (xpos, xquat); a frame's pose in its parent is
``p = R_parent^T (x_child - x_parent)``, ``q = conj(q_parent) q_child``. Bodies whose parent
is MuJoCo's world body (the free base, the free target) hang under ``world``. Sites have
constant poses in their bodies (site_pos, site_quat).

The arithmetic is a dozen numpy calls (``(q_a q_b^T).ravel() @ S.T`` with the structure
matrices below, and ``einsum('nba,nb->na', R, d)``; about 35 us per step for 16 bodies), or,
in a run that has numba loaded already (the compiled evaluator), one compiled kernel
(``tf_kernels.relative_poses``, about 4 us) with the same operations in the same order (BLAS
sums each output over k = 0..15 in order, zero terms included): the tests hold the two to the
same bits, so /tf's bytes do not depend on the path.

The message is written by ``tf_encoder.TfEncoder`` straight to the Protobuf wire format:
filling the SDK's typed ``foxglove.FrameTransforms`` costs about 185 us per step for this
model's 22 frames (measured), the encoder about a hundredth of that.
"""

from __future__ import annotations

import sys

import numpy as np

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


class TfTree:
    """Frames of ``/tf`` for a MuJoCo model and their parent-relative poses at a state.

    frames: (parent, child) names, bodies 1..nbody-1 in model order, then named sites.
    """

    def __init__(self, model, include_sites: bool = True, compiled: bool | None = None):
        """compiled: the numba kernel (None: if numba is loaded already; numba costs about 50 MB
        resident, which a numpy-evaluator run does not pay for its log)."""
        self.compiled = "numba" in sys.modules if compiled is None else bool(compiled)
        names = body_names(model)
        parent = np.asarray(model.body_parentid, dtype=np.int64)
        self.nbody = int(model.nbody)
        self.parent = parent
        self._par = np.ascontiguousarray(parent[1:])  # each body's parent, bodies 1..
        # bodies under MuJoCo's world body, which sits at the origin unrotated: their world poses as they are
        self._world = np.flatnonzero(self._par == 0)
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
        if self.compiled:
            from .tf_kernels import relative_poses

            relative_poses(xpos, xquat, self._par, ROT, CONJ_MUL, pos, quat)
            return pos, quat
        par, world = self._par, self._world
        qp = xquat[par]
        rot = ((qp[:, :, None] * qp[:, None, :]).reshape(-1, 16) @ ROT.T).reshape(-1, 3, 3)
        pos[:] = np.einsum("nba,nb->na", rot, xpos[1:] - xpos[par])  # R_parent^T d
        quat[:] = (qp[:, :, None] * xquat[1:][:, None, :]).reshape(-1, 16) @ CONJ_MUL.T  # conj(q_p) q_c
        pos[world], quat[world] = xpos[world + 1], xquat[world + 1]
        return pos, quat
