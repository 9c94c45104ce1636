"""foxglove.FrameTransforms messages written straight to Protobuf bytes, for the /tf topic.

Every pose has a fixed byte layout, so a step fills a preallocated buffer instead of
building protobuf objects (tests check the bytes decode to the same message as the
official classes build)."""

from __future__ import annotations

import numpy as np

from ..errors import MjspaceError

__all__ = ["TfEncoder"]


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
_OFFSET = {name: _POSE_DTYPE.fields[name][1] for name in _POSE_DTYPE.names}  # type: ignore[index, union-attr]
_GAPS = [("tx", "ty"), ("ty", "tz"), ("rx", "ry"), ("ry", "rz"), ("rz", "rw")]
assert all(_OFFSET[b] - _OFFSET[a] == 9 for a, b in _GAPS)  # the strided views of TfEncoder
_XYZW = [1, 2, 3, 0]  # the rotation's field order in the bytes, from a [w, x, y, z] quaternion


class TfEncoder:
    """Wire-format encoder of one foxglove.FrameTransforms message per step.

    Filling protobuf objects field by field costs about 35 us per step for 20 frames; this
    writes the same bytes layout from a numpy record array (about a third of that). The
    field numbers are checked against the installed schema at construction, and the
    tests decode the bytes with the schema's own classes.
    """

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
                "update mjspace/recorders/tf_encoder.py:TfEncoder"
            )
        n = len(frames)
        self.n = n
        self.poses = p = np.zeros(n, dtype=_POSE_DTYPE)
        p["t_tag"], p["t_len"] = 0x22, 27
        p["tx_tag"], p["ty_tag"], p["tz_tag"] = 0x09, 0x11, 0x19
        p["r_tag"], p["r_len"] = 0x2A, 36
        p["rx_tag"], p["ry_tag"], p["rz_tag"], p["rw_tag"] = 0x09, 0x11, 0x19, 0x21
        p["rw"] = 1.0
        # The poses' doubles as two strided (n, 3) and (n, 4) views (x, y, z and x, y, z, w are 9
        # bytes apart, a tag byte between): a step writes them in two assignments, not seven.
        buf, stride = p.view(np.uint8), _POSE_DTYPE.itemsize
        self._translation = np.ndarray((n, 3), "<f8", buf, _OFFSET["tx"], (stride, 9))
        self._rotation = np.ndarray((n, 4), "<f8", buf, _OFFSET["rx"], (stride, 9))
        self.names = [_len_field(0x12, par.encode()) + _len_field(0x1A, ch.encode()) for par, ch in frames]
        self._layouts: dict[int, _Layout] = {}

    def set(self, rows: slice | np.ndarray, pos: np.ndarray, quat_wxyz: np.ndarray) -> None:
        """Poses of frames `rows`: positions (k, 3) [m] and quaternions (k, 4) [w, x, y, z]."""
        self._translation[rows] = pos
        self._rotation[rows] = np.asarray(quat_wxyz)[:, _XYZW]

    def encode(self, ns: int) -> bytes:
        sec, nsec = divmod(int(ns), 1_000_000_000)
        ts = (b"\x08" + _varint(sec) if sec else b"") + (b"\x10" + _varint(nsec) if nsec else b"")
        ts = b"\x0a" + _varint(len(ts)) + ts
        lay = self._layouts.get(len(ts))
        if lay is None:  # one layout per timestamp length (a handful of values per run)
            lay = self._layouts[len(ts)] = _Layout(self.names, len(ts))
        # the message's bytes but the timestamps and poses are fixed: two scattered writes fill those
        msg = lay.template.copy()
        msg[lay.ts_at] = np.frombuffer(ts, np.uint8)
        msg[lay.pose_at] = self.poses.view(np.uint8)
        return msg.tobytes()


class _Layout:
    """One FrameTransforms message's bytes for timestamps of one encoded length: every frame's
    [length-delimited header, timestamp, names, pose], with the positions of the timestamps'
    bytes (n, len_ts) and of the poses' bytes (n * 67,) in it."""

    def __init__(self, names: list[bytes], len_ts: int):
        parts, ts_at, pose_at, at = [], [], [], 0
        for nm in names:
            head = b"\x0a" + _varint(len_ts + len(nm) + _POSE_BYTES)
            at += len(head)
            ts_at.append(np.arange(at, at + len_ts))
            at += len_ts + len(nm)
            pose_at.append(np.arange(at, at + _POSE_BYTES))
            at += _POSE_BYTES
            parts.append(head + bytes(len_ts) + nm + bytes(_POSE_BYTES))
        self.template = np.frombuffer(b"".join(parts), np.uint8).copy()
        self.ts_at = np.array(ts_at, dtype=np.intp).reshape(len(names), len_ts)
        self.pose_at = np.concatenate(pose_at) if pose_at else np.zeros(0, np.intp)
