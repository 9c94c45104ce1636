"""``/tf`` as the model's kinematic tree: each body under its parent body, each named site under its body.

MuJoCo gives world poses (xpos, xquat); a frame's pose in its parent is
``p = R_parent^T (x_child - x_parent)``, ``q = conj(q_parent) q_child``. Bodies whose parent
is MuJoCo's world body (the free base, the free target) hang under ``world``. Sites have
constant poses in their bodies (site_pos, site_quat).

The message is written by :class:`TfEncoder` straight to the Protobuf wire format: filling
the SDK's typed ``foxglove.FrameTransforms`` costs about 185 us per step for this model's 22
frames (measured), the encoder about a tenth of that. The field numbers are checked against
the published schema at construction, and the tests decode the bytes with the schema's own
classes.
"""

from __future__ import annotations

import numpy as np

from ..errors import MjspaceError
from .geometry import body_names, site_frames

__all__ = ["TfTree", "TfEncoder", "quat_conj_mul", "quat_to_mat_batch"]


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
        self.frames = [(names[int(parent[i])] if parent[i] != 0 else "world", names[i]) for i in range(1, model.nbody)]
        sites = site_frames(model) if include_sites else []
        self.frames += [(names[bid], name) for name, bid, _p, _q in sites]
        self.site_pos = np.array([s[2] for s in sites]).reshape(-1, 3)
        self.site_quat = np.array([s[3] for s in sites]).reshape(-1, 4)

    def body_poses(self, xpos: np.ndarray, xquat: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Poses of bodies 1.. in their parents: (nbody-1, 3) and (nbody-1, 4) [w, x, y, z]."""
        xpos, xquat = np.asarray(xpos), np.asarray(xquat)
        par = self.parent[1:]
        qp = xquat[par]
        pos = np.einsum("nba,nb->na", quat_to_mat_batch(qp), xpos[1:] - xpos[par])  # R_parent^T d
        quat = quat_conj_mul(qp, xquat[1:])
        world = par == 0  # MuJoCo's world body sits at the origin, unrotated: keep the exact values
        pos[world], quat[world] = xpos[1:][world], xquat[1:][world]
        return pos, quat


def _varint(n: int) -> bytes:
    n &= 0xFFFFFFFFFFFFFFFF  # int64 two's complement, as protobuf encodes negatives
    out = bytearray()
    while True:
        b = n & 0x7F
        n >>= 7
        if n:
            out.append(b | 0x80)
        else:
            out.append(b)
            return bytes(out)


def _len_field(tag: int, payload: bytes) -> bytes:
    return bytes([tag]) + _varint(len(payload)) + payload


# translation (field 4, Vector3 x=1 y=2 z=3) and rotation (field 5, Quaternion x=1 y=2 z=3 w=4),
# every double written (explicit zeros are valid proto3), so each pose has a fixed 67-byte layout.
_POSE_DTYPE = np.dtype(
    [
        ("t_tag", "u1"),
        ("t_len", "u1"),
        ("tx_tag", "u1"),
        ("tx", "<f8"),
        ("ty_tag", "u1"),
        ("ty", "<f8"),
        ("tz_tag", "u1"),
        ("tz", "<f8"),
        ("r_tag", "u1"),
        ("r_len", "u1"),
        ("rx_tag", "u1"),
        ("rx", "<f8"),
        ("ry_tag", "u1"),
        ("ry", "<f8"),
        ("rz_tag", "u1"),
        ("rz", "<f8"),
        ("rw_tag", "u1"),
        ("rw", "<f8"),
    ]
)
_POSE_BYTES = _POSE_DTYPE.itemsize  # 67


class TfEncoder:
    """Wire-format encoder of one foxglove.FrameTransforms message per step."""

    def __init__(self, frames: list[tuple[str, str]]):
        from foxglove_schemas_protobuf.FrameTransform_pb2 import FrameTransform
        from foxglove_schemas_protobuf.FrameTransforms_pb2 import FrameTransforms

        ft = FrameTransform.DESCRIPTOR.fields_by_name
        want = {"timestamp": 1, "parent_frame_id": 2, "child_frame_id": 3, "translation": 4, "rotation": 5}
        ok = FrameTransforms.DESCRIPTOR.fields_by_name["transforms"].number == 1
        ok &= all(ft[k].number == v for k, v in want.items())
        ok &= [(f.name, f.number) for f in ft["translation"].message_type.fields] == [("x", 1), ("y", 2), ("z", 3)]
        ok &= [(f.name, f.number) for f in ft["rotation"].message_type.fields] == [
            ("x", 1),
            ("y", 2),
            ("z", 3),
            ("w", 4),
        ]
        ok &= [(f.name, f.number) for f in ft["timestamp"].message_type.fields] == [("seconds", 1), ("nanos", 2)]
        if not ok:
            raise MjspaceError(
                "foxglove.FrameTransform's field numbers differ from the ones this encoder writes; "
                "update mjspace/recorders/tf_tree.py:TfEncoder"
            )
        n = len(frames)
        self.n = n
        self.poses = p = np.zeros(n, dtype=_POSE_DTYPE)
        p["t_tag"], p["t_len"] = 0x22, 27
        p["tx_tag"], p["ty_tag"], p["tz_tag"] = 0x09, 0x11, 0x19
        p["r_tag"], p["r_len"] = 0x2A, 36
        p["rx_tag"], p["ry_tag"], p["rz_tag"], p["rw_tag"] = 0x09, 0x11, 0x19, 0x21
        p["rw"] = 1.0
        self.names = [_len_field(0x12, par.encode()) + _len_field(0x1A, ch.encode()) for par, ch in frames]
        self.fixed_len = [len(nm) + _POSE_BYTES for nm in self.names]
        self._heads: dict[int, list[bytes]] = {}

    def set(self, rows, pos: np.ndarray, quat_wxyz: np.ndarray) -> None:
        p = self.poses
        p["tx"][rows], p["ty"][rows], p["tz"][rows] = pos[:, 0], pos[:, 1], pos[:, 2]
        p["rw"][rows], p["rx"][rows], p["ry"][rows], p["rz"][rows] = (
            quat_wxyz[:, 0],
            quat_wxyz[:, 1],
            quat_wxyz[:, 2],
            quat_wxyz[:, 3],
        )

    def encode(self, ns: int) -> bytes:
        sec, nsec = divmod(int(ns), 1_000_000_000)
        ts = (b"\x08" + _varint(sec) if sec else b"") + (b"\x10" + _varint(nsec) if nsec else b"")
        ts = b"\x0a" + _varint(len(ts)) + ts
        heads = self._heads.get(len(ts))
        if heads is None:  # one list per timestamp length (a handful of values per run)
            heads = self._heads[len(ts)] = [b"\x0a" + _varint(len(ts) + k) for k in self.fixed_len]
        raw = self.poses.tobytes()
        B = _POSE_BYTES
        return b"".join(
            [b"".join((h, ts, nm, raw[i * B : i * B + B])) for i, (h, nm) in enumerate(zip(heads, self.names))]
        )
