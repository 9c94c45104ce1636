"""foxglove.FrameTransforms messages written straight to Protobuf bytes, for the /tf topic.

Every pose has a fixed byte layout, so a step copies a template of the message and writes
the timestamps' and the poses' bytes into it (two numpy scatters, or one compiled kernel,
``tf_kernels.fill``, in a run that has numba loaded) instead of building protobuf objects
(tests check the bytes against a reference written field by field, and decode them with the
official classes)."""

from __future__ import annotations

import sys

import numpy as np

from ..errors import MjspaceError

__all__ = ["TfEncoder"]


def _varint(n: int) -> bytes:
    n &= 0xFFFFFFFFFFFFFFFF  # int64 two's complement, as protobuf encodes negatives
    out = bytearray()
    while n > 0x7F:
        out.append((n & 0x7F) | 0x80)
        n >>= 7
    out.append(n)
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
_OFFSET = {name: _POSE_DTYPE.fields[name][1] for name in _POSE_DTYPE.names}  # type: ignore[index, union-attr]
# where each double sits in a pose's bytes: translation x, y, z; rotation x, y, z, w from a
# [w, x, y, z] quaternion's elements 1, 2, 3, 0
_TRANSLATION_AT = np.array([_OFFSET[k] for k in ("tx", "ty", "tz")], dtype=np.int64)
_ROTATION_AT = np.array([_OFFSET[k] for k in ("rx", "ry", "rz", "rw")], dtype=np.int64)
_XYZW = np.array([1, 2, 3, 0], dtype=np.int64)
_DOUBLES_AT = (_TRANSLATION_AT, _ROTATION_AT, _XYZW)  # the kernel's last three arguments


def _pose_template() -> bytes:
    """One pose's bytes with its tags and lengths, every double 0 (a default the steps overwrite)."""
    p = np.zeros(1, dtype=_POSE_DTYPE)
    p["t_tag"], p["t_len"] = 0x22, 27
    p["tx_tag"], p["ty_tag"], p["tz_tag"] = 0x09, 0x11, 0x19
    p["r_tag"], p["r_len"] = 0x2A, 36
    p["rx_tag"], p["ry_tag"], p["rz_tag"], p["rw_tag"] = 0x09, 0x11, 0x19, 0x21
    return p.tobytes()


class TfEncoder:
    """Wire-format encoder of one foxglove.FrameTransforms message per step.

    Filling protobuf objects field by field costs about 35 us per step for 20 frames; this
    copies the message's fixed bytes and writes the timestamps and the doubles into them
    (about 8 us, 20 us without numba). The field numbers are checked against the installed schema at
    construction, and the tests decode the bytes with the schema's own classes.

    pos (n, 3) [m] and quat (n, 4) [w, x, y, z]: the frames' poses in their parents, which
    encode() writes; fill them in place (``set`` or a kernel's output arrays).
    """

    def __init__(self, frames: list[tuple[str, str]], compiled: bool | None = None):
        """compiled: the numba kernel (None: if numba is loaded already, as TfTree)."""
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
                "update mjspace/recorders/tf_encoder.py:TfEncoder"
            )
        if sys.byteorder != "little":  # protobuf's doubles are little-endian; the kernel copies the host's bytes
            raise MjspaceError("the /tf encoder writes doubles in the host's byte order and needs a little-endian host")
        n = len(frames)
        self.n = n
        self.compiled = "numba" in sys.modules if compiled is None else bool(compiled)
        self.pos = np.zeros((n, 3))
        self.quat = np.zeros((n, 4))
        self.quat[:, 0] = 1.0
        self.names = [_len_field(0x12, par.encode()) + _len_field(0x1A, ch.encode()) for par, ch in frames]
        self._layouts: dict[int, _Layout] = {}

    def set(self, rows: slice | np.ndarray, pos: np.ndarray, quat_wxyz: np.ndarray) -> None:
        """Poses of frames `rows`: positions (k, 3) [m] and quaternions (k, 4) [w, x, y, z]."""
        self.pos[rows] = pos
        self.quat[rows] = quat_wxyz

    def encode(self, ns: int) -> bytes:
        """The message of the current poses, every frame stamped `ns` [ns]."""
        sec, nsec = divmod(int(ns), 1_000_000_000)
        ts = (b"\x08" + _varint(sec) if sec else b"") + (b"\x10" + _varint(nsec) if nsec else b"")
        ts = b"\x0a" + _varint(len(ts)) + ts
        lay = self._layouts.get(len(ts))
        if lay is None:  # one layout per timestamp length (a handful of values per run)
            lay = self._layouts[len(ts)] = _Layout(self.names, len(ts))
        msg = lay.template.copy()
        if self.compiled:
            from .tf_kernels import fill

            fill(msg, lay.ts_at, np.frombuffer(ts, np.uint8), lay.pose_at, self.pos, self.quat, *_DOUBLES_AT)
        else:
            msg[lay.ts_at[:, None] + np.arange(len(ts))] = np.frombuffer(ts, np.uint8)
            doubles = np.concatenate([self.pos, self.quat[:, _XYZW]], axis=1)  # (n, 7): x y z, x y z w
            msg[lay.doubles_at] = doubles.astype("<f8").view(np.uint8).reshape(self.n, 7, 8)
        return msg.tobytes()


class _Layout:
    """One FrameTransforms message's bytes for timestamps of one encoded length: every frame's
    [length-delimited header, timestamp, names, pose] (the poses' tags in place, doubles 0),
    with where each frame's timestamp (n,) and pose (n,) start in it."""

    def __init__(self, names: list[bytes], len_ts: int):
        pose = _pose_template()
        parts, ts_at, pose_at, at = [], [], [], 0
        for nm in names:
            head = b"\x0a" + _varint(len_ts + len(nm) + _POSE_BYTES)
            at += len(head)
            ts_at.append(at)
            at += len_ts + len(nm)
            pose_at.append(at)
            at += _POSE_BYTES
            parts.append(head + bytes(len_ts) + nm + pose)
        self.template = np.frombuffer(b"".join(parts), np.uint8).copy()
        self.ts_at = np.array(ts_at, dtype=np.int64)
        self.pose_at = np.array(pose_at, dtype=np.int64)
        # (n, 7, 8): where each pose's doubles' bytes go, for the numpy path
        at7 = np.concatenate([_TRANSLATION_AT, _ROTATION_AT])
        self.doubles_at = self.pose_at[:, None, None] + at7[None, :, None] + np.arange(8)[None, None, :]
