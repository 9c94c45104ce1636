"""``/tf`` as the model's kinematic tree: each body under its parent body, each named site under its body.

MuJoCo gives world poses (xpos, xquat); a frame's pose in its parent is
``p = R_parent^T (x_child - x_parent)``, ``q = conj(q_parent) q_child``. Bodies whose parent
is MuJoCo's world body (the free base, the free target) hang under ``world``. Sites have
constant poses in their bodies (site_pos, site_quat).

The message is written by ``tf_encoder.TfEncoder`` straight to the Protobuf wire format:
filling the SDK's typed ``foxglove.FrameTransforms`` costs about 185 us per step for this
model's 22 frames (measured), the encoder about a tenth of that.
"""

from __future__ import annotations

import numpy as np

from .scene import body_names, site_frames

__all__ = ["TfTree", "quat_conj_mul", "quat_to_mat_batch"]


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
    """Bilinear forms as (out, 16) matrices over the outer product a_i b_j of two quaternions:
    conj(a) * b (4 rows), and the rotation matrix of a, R(a)_kl = (a e_l conj(a))_k (9 rows, a = b)."""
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


# One matrix product per batch instead of ~30 small numpy calls (60 -> 15 us for 21 bodies).
_CONJ_MUL, _ROT = _structure()


def quat_conj_mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """conj(a) * b for quaternions [w, x, y, z], batched over the first axis."""
    return (a[:, :, None] * b[:, None, :]).reshape(-1, 16) @ _CONJ_MUL.T


def quat_to_mat_batch(q: np.ndarray) -> np.ndarray:
    """Rotation matrices (N, 3, 3) of unit quaternions (N, 4) [w, x, y, z]."""
    return ((q[:, :, None] * q[:, None, :]).reshape(-1, 16) @ _ROT.T).reshape(-1, 3, 3)


class TfTree:
    """Frames of ``/tf`` for a MuJoCo model and their parent-relative poses at a state.

    frames: (parent, child) names, bodies 1..nbody-1 in model order, then named sites.
    """

    def __init__(self, model, include_sites: bool = True):
        names = body_names(model)
        parent = np.asarray(model.body_parentid, dtype=int)
        self.nbody = int(model.nbody)
        self.parent = parent
        self._par = parent[1:]  # each body's parent, bodies 1..
        # bodies under MuJoCo's world body, which sits at the origin unrotated: their world poses as they are
        self._world = np.flatnonzero(self._par == 0)
        self._world_body = self._world + 1
        self.frames = [(names[int(parent[i])] if parent[i] != 0 else "world", names[i]) for i in range(1, model.nbody)]
        sites = site_frames(model) if include_sites else []
        self.frames += [(names[bid], name) for name, bid, _p, _q in sites]
        self.site_pos = np.array([s[2] for s in sites]).reshape(-1, 3)
        self.site_quat = np.array([s[3] for s in sites]).reshape(-1, 4)

    def body_poses(self, xpos: np.ndarray, xquat: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Poses of bodies 1.. in their parents: (nbody-1, 3) and (nbody-1, 4) [w, x, y, z]."""
        xpos, xquat = np.asarray(xpos), np.asarray(xquat)
        par, world, wb = self._par, self._world, self._world_body
        qp = xquat[par]
        pos = np.einsum("nba,nb->na", quat_to_mat_batch(qp), xpos[1:] - xpos[par])  # R_parent^T d
        quat = quat_conj_mul(qp, xquat[1:])
        pos[world], quat[world] = xpos[wb], xquat[wb]
        return pos, quat
