"""The /tf paths (issue 18): the compiled relative-pose kernel and TfTree's numpy path give
the numpy form bit for bit, the encoder's bytes (either path) equal a reference written field
by field with ``struct``, and the MCAP file holds exactly those bytes, in zstd chunks.

The numpy form below is main's TfTree.body_poses before the kernel: the bytes every earlier
run.mcap holds. BLAS sums each output of ``(q_a q_b^T).ravel() @ S.T`` over k = 0..15 in order
(zero terms included, which decides the sign of a zero); the kernel does the same, so the
equality is exact, not within a tolerance.
"""

from __future__ import annotations

import struct

import numpy as np
import pytest
from _records import make_context, make_records, model
from mcap.reader import make_reader
from mcap.records import Chunk
from mcap.stream_reader import StreamReader

from mjspace.recorders import McapRecorder
from mjspace.recorders.tf_encoder import TfEncoder
from mjspace.recorders.tf_tree import CONJ_MUL, ROT, TfTree


def _numpy_body_poses(tree: TfTree, xpos: np.ndarray, xquat: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Bodies 1..'s poses in their parents, as numpy computed them before the kernel."""
    par = tree.parent[1:]
    world = np.flatnonzero(par == 0)
    qp = xquat[par]
    rot = ((qp[:, :, None] * qp[:, None, :]).reshape(-1, 16) @ ROT.T).reshape(-1, 3, 3)
    pos = np.einsum("nba,nb->na", rot, xpos[1:] - xpos[par])
    quat = (qp[:, :, None] * xquat[1:][:, None, :]).reshape(-1, 16) @ CONJ_MUL.T
    pos[world], quat[world] = xpos[world + 1], xquat[world + 1]
    return pos, quat


def _states(n_random: int = 300):
    """World poses: the real model's along a run, then random ones with zeros, negative zeros,
    unnormalised quaternions and large positions."""
    for rec in make_records(40):
        yield rec.body_pos, rec.body_quat
    rng = np.random.default_rng(11)
    nbody = model().nbody
    for it in range(n_random):
        xpos = rng.normal(size=(nbody, 3)) * [1e-3, 1.0, 1e3][it % 3]
        xquat = rng.normal(size=(nbody, 4))
        if it % 2:
            xquat /= np.linalg.norm(xquat, axis=1, keepdims=True)
        k = rng.integers(0, nbody, 6)
        xquat[k, rng.integers(0, 4, 6)] = 0.0 if it % 4 < 2 else -0.0
        xpos[k[:3], rng.integers(0, 3, 3)] = -0.0 if it % 3 else 0.0
        yield xpos, xquat


@pytest.mark.parametrize("compiled", [True, False])
def test_poses_equal_the_numpy_form_bit_for_bit(compiled):
    tree = TfTree(model(), compiled=compiled)
    n = 0
    for xpos, xquat in _states():
        pos, quat = tree.body_poses(xpos, xquat)
        ref_pos, ref_quat = _numpy_body_poses(tree, xpos, xquat)
        assert pos.tobytes() == ref_pos.tobytes() and quat.tobytes() == ref_quat.tobytes()
        n += 1
    assert n == 340


def test_body_poses_refuses_wrong_shapes():
    """The kernel checks no bounds: body_poses does, before calling it."""
    tree = TfTree(model(), compiled=True)
    nb = tree.nbody
    with pytest.raises(ValueError, match="want"):
        tree.body_poses(np.zeros((nb - 1, 3)), np.zeros((nb - 1, 4)))
    with pytest.raises(ValueError, match="want"):
        tree.body_poses(np.zeros((nb, 3)), np.zeros((nb, 4)), out=(np.zeros((nb, 3)), np.zeros((nb, 4))))


def _varint(n: int) -> bytes:
    n &= (1 << 64) - 1
    out = b""
    while True:
        out += bytes([(n & 0x7F) | (0x80 if n > 0x7F else 0)])
        n >>= 7
        if not n:
            return out


def _field(tag: int, payload: bytes) -> bytes:
    return bytes([tag]) + _varint(len(payload)) + payload


def _reference_message(frames, pos, quat, ns: int) -> bytes:
    """FrameTransforms field by field: each FrameTransform (field 1) of timestamp (1, zero
    seconds and nanos left out as proto3 does), parent (2), child (3), translation (4: x y z as
    fixed64, every double written) and rotation (5: x y z w)."""
    sec, nsec = divmod(ns, 10**9)
    ts = (b"\x08" + _varint(sec) if sec else b"") + (b"\x10" + _varint(nsec) if nsec else b"")
    out = b""
    for (par, ch), p, q in zip(frames, pos, quat):
        tr = b"".join(struct.pack("<Bd", tag, float(v)) for tag, v in zip((0x09, 0x11, 0x19), p))
        w, x, y, z = (float(v) for v in q)
        rot = b"".join(struct.pack("<Bd", tag, v) for tag, v in zip((0x09, 0x11, 0x19, 0x21), (x, y, z, w)))
        body = _field(0x0A, ts) + _field(0x12, par.encode()) + _field(0x1A, ch.encode())
        out += _field(0x0A, body + _field(0x22, tr) + _field(0x2A, rot))
    return out


@pytest.mark.parametrize("compiled", [True, False])
def test_encoder_bytes_equal_the_reference(compiled):
    from foxglove_schemas_protobuf.FrameTransforms_pb2 import FrameTransforms

    rng = np.random.default_rng(5)
    frames = [("world", "base"), ("base", "left/link1"), ("base", "ünïcode/ee"), ("world", "x" * 200)]
    enc = TfEncoder(frames, compiled=compiled)
    for ns in (0, 1, 999, 10**9, 12_345_678_901, 2**40 + 7):
        pos, quat = rng.normal(size=(4, 3)), rng.normal(size=(4, 4))
        pos[0], quat[1, 2], quat[2] = 0.0, -0.0, [np.inf, np.nan, -np.inf, 1e-300]
        enc.set(slice(0, 4), pos, quat)
        data = enc.encode(ns)
        assert data == _reference_message(frames, pos, quat, ns)
        assert len(FrameTransforms.FromString(data).transforms) == 4  # and the schema's classes read it


def test_mcap_tf_messages_are_the_reference_bytes_in_zstd_chunks(tmp_path):
    recs = make_records(30)
    rec_ = McapRecorder(flush_every=7)
    rec_.open(make_context(tmp_path))
    for r in recs:
        rec_.record(r)
    rec_.close({"ended": "completed"})
    tree = TfTree(model())
    nb = tree.nbody - 1
    seen = 0
    with open(tmp_path / "run.mcap", "rb") as f:
        for _schema, _channel, message in make_reader(f).iter_messages(topics=["/tf"]):
            r = recs[message.sequence - 1]
            pos, quat = _numpy_body_poses(tree, r.body_pos, r.body_quat)
            pos = np.vstack([pos, tree.site_pos])
            quat = np.vstack([quat, tree.site_quat])
            assert message.data == _reference_message(tree.frames, pos, quat, message.log_time)
            assert message.log_time == int(round(r.time * 1e9))
            seen += 1
    assert seen == len(recs) and len(tree.frames) > nb
    with open(tmp_path / "run.mcap", "rb") as f:
        chunks = [r for r in StreamReader(f, emit_chunks=True).records if isinstance(r, Chunk)]
    # Foxglove, the mcap readers and Rerun's importer read zstd at any level. Chunks: the scene's
    # (written at open), one per 7 steps, the last 2 steps' at close
    assert len(chunks) == 1 + 30 // 7 + 1 and {c.compression for c in chunks} == {"zstd"}
