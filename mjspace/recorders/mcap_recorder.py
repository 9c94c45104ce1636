"""MCAP recorder: one ``run.mcap`` per run, readable by Foxglove and by Rerun's MCAP importer.

Channels (log_time = sim time in ns, sequence = control step):

- ``/tf``      ``foxglove.FrameTransforms`` (Protobuf): every body's pose (parent ``world``,
  child = body name, MuJoCo xpos/xquat) and every named site (parent = its body).
- ``/scene``   ``foxglove.SceneUpdate`` (Protobuf), once at log_time 0: one entity per body,
  ``frame_id`` = body name, frame-locked, holding the body's MuJoCo geoms.
- ``/mjspace/state``, ``/mjspace/command``, ``/mjspace/metrics``, ``/mjspace/momentum``:
  JSON with jsonschema schemas (see ``_SCHEMAS``). Quaternions are [w, x, y, z], twists
  [linear; angular], all inertial frame unless stated; non-finite numbers are written as null.

Attachments: the MJCF (``space_robot.xml``), the scenario (``scenario.toml``) and, at
close, the run summary (``summary.json``). Metadata record ``mjspace`` = ``ctx.metadata``.

Crash safety: messages go into a chunk that is closed and written every ``flush_every``
steps, so a process killed mid-run leaves every completed chunk readable by a
non-seeking reader (``make_reader`` on a non-seekable stream). ``close()`` writes the
summary section; without it a seeking reader refuses the file.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, BinaryIO

import numpy as np

from ..errors import MjspaceError
from .record import Recorder, RunContext, StepRecord

__all__ = ["McapRecorder", "GeomShape", "model_shapes", "body_names", "site_frames", "MCAP_FILENAME"]

MCAP_FILENAME = "run.mcap"
VISIBLE_GEOM_GROUPS = (0, 1, 2)  # what MuJoCo's viewer shows by default

# MuJoCo geom types (mjtGeom) drawn; planes, height fields and SDFs are skipped.
_GEOM_KIND = {2: "sphere", 3: "capsule", 4: "ellipsoid", 5: "cylinder", 6: "box", 7: "mesh"}


# ----------------------------------------------------------------------------------------
# Model geometry, shared with the Rerun recorder
# ----------------------------------------------------------------------------------------


@dataclass
class GeomShape:
    """One drawable MuJoCo geom, in its body's frame."""

    geom_id: int
    body_id: int
    kind: str  # "box" | "sphere" | "ellipsoid" | "capsule" | "cylinder" | "mesh"
    pos: np.ndarray  # (3,) geom origin in the body frame
    quat: np.ndarray  # (4,) [w, x, y, z] geom orientation in the body frame
    size: np.ndarray  # (3,) MuJoCo geom_size: box half sizes; capsule/cylinder (radius, half length)
    rgba: np.ndarray  # (4,) in [0, 1]
    vertices: np.ndarray | None = None  # mesh only: (V, 3) in the geom frame
    faces: np.ndarray | None = None  # mesh only: (F, 3) vertex indices


def body_names(model) -> list[str]:
    """Body names in model order; unnamed bodies become ``body<i>``."""
    import mujoco

    out = []
    for i in range(model.nbody):
        name = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, i)
        out.append(name if name else f"body{i}")
    return out


def site_frames(model) -> list[tuple[str, int, np.ndarray, np.ndarray]]:
    """Named sites as (name, body id, pos in body frame, quat [w,x,y,z] in body frame)."""
    import mujoco

    out = []
    for i in range(model.nsite):
        name = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_SITE, i)
        if name:
            out.append((name, int(model.site_bodyid[i]), model.site_pos[i].copy(), model.site_quat[i].copy()))
    return out


def model_shapes(model, groups=VISIBLE_GEOM_GROUPS) -> list[GeomShape]:
    """The model's drawable geoms (type, size, pose in body frame, colour), read from MjModel.

    Colour: the material's rgba when the geom has a material, else geom_rgba. Geoms with
    alpha 0, outside ``groups``, or of a type with no finite shape (plane, hfield, sdf)
    are left out.
    """
    shapes = []
    for g in range(model.ngeom):
        kind = _GEOM_KIND.get(int(model.geom_type[g]))
        if kind is None or int(model.geom_group[g]) not in groups:
            continue
        matid = int(model.geom_matid[g])
        rgba = np.array(model.mat_rgba[matid] if matid >= 0 else model.geom_rgba[g], dtype=float)
        if rgba[3] <= 0.0:
            continue
        verts = faces = None
        if kind == "mesh":
            mid = int(model.geom_dataid[g])
            va, vn = int(model.mesh_vertadr[mid]), int(model.mesh_vertnum[mid])
            fa, fn = int(model.mesh_faceadr[mid]), int(model.mesh_facenum[mid])
            verts = np.array(model.mesh_vert[va : va + vn], dtype=float)
            faces = np.array(model.mesh_face[fa : fa + fn], dtype=np.int64)
        shapes.append(
            GeomShape(
                geom_id=g,
                body_id=int(model.geom_bodyid[g]),
                kind=kind,
                pos=np.array(model.geom_pos[g], dtype=float),
                quat=np.array(model.geom_quat[g], dtype=float),
                size=np.array(model.geom_size[g], dtype=float),
                rgba=rgba,
                vertices=verts,
                faces=faces,
            )
        )
    return shapes


def _quat_rotate(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Rotate v by the unit quaternion q = [w, x, y, z]."""
    w, u = q[0], q[1:]
    return v + 2.0 * np.cross(u, np.cross(u, v) + w * v)


# ----------------------------------------------------------------------------------------
# JSON
# ----------------------------------------------------------------------------------------

_NUM = {"type": ["number", "null"]}


def _vec(n: int | None, desc: str) -> dict:
    s: dict[str, Any] = {"type": "array", "items": _NUM, "description": desc}
    if n is not None:
        s["minItems"] = s["maxItems"] = n
    return s


def _num(desc: str) -> dict:
    return {"type": ["number", "null"], "description": desc}


_COMMON = {
    "step": {"type": "integer", "description": "control step index, 0-based"},
    "time": _num("simulation time [s]"),
}


def _schema(title: str, desc: str, props: dict) -> dict:
    return {
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "title": title,
        "description": desc + " Non-finite numbers are null.",
        "type": "object",
        "properties": {**_COMMON, **props},
        "required": ["step", "time"],
    }


_SCHEMAS = {
    "/mjspace/state": _schema(
        "mjspace.State",
        "Plant state at one control step; vectors in the inertial frame unless stated.",
        {
            "qpos": _vec(None, "MuJoCo qpos, model order (free-joint quaternions [w, x, y, z])"),
            "qvel": _vec(None, "MuJoCo qvel, model order (free-joint angular velocity in the BODY frame)"),
            "base_pos": _vec(3, "base position [m]"),
            "base_quat": _vec(4, "base orientation [w, x, y, z]"),
            "base_twist": _vec(6, "base twist [v (m/s); w (rad/s)], inertial frame"),
            "theta": _vec(None, "joint angles [rad], joint_names order"),
            "thetadot": _vec(None, "joint rates [rad/s]"),
            "target_pos": _vec(3, "target position [m]"),
            "target_quat": _vec(4, "target orientation [w, x, y, z]"),
            "target_twist": _vec(6, "target twist [v (m/s); w (rad/s)], inertial frame"),
        },
    ),
    "/mjspace/command": _schema(
        "mjspace.Command",
        "Controller output at one control step.",
        {
            "command": _vec(None, "joint-rate command [rad/s]"),
            "controller": {"type": "string"},
            "solver_status": {"type": "string", "description": "solved | relaxed | pinv | ..."},
            "solver_iterations": {"type": "integer"},
            "equality_miss": _num("|J thetadot - rhs| of the closed-chain equality"),
            "relaxed": {"type": "boolean", "description": "the rate limits could not meet the equality"},
            "damping": _num("damping added to J J^T"),
            "control_time": _num("wall time of the control step [s]"),
        },
    ),
    "/mjspace/metrics": _schema(
        "mjspace.Metrics",
        "Manipulability, tracking and weld errors, and the reference, at one control step.",
        {
            "mw": _num("manipulability m^w = det(M)^(-1/2)"),
            "ms": _num("task compatibility m^s = (u^T M u)^(-1/2)"),
            "track_err_pos": _num("|r_t - r_t^d| [m]"),
            "track_err_rot": _num("|log(R_t^d R_t^T)| [rad] (null when attitude is free)"),
            "weld_err_pos": _num("max weld position violation [m]"),
            "weld_err_rot": _num("max weld rotation violation [rad]"),
            "target_pos_des": _vec(3, "desired target position [m]"),
            "target_quat_des": _vec(4, "desired target orientation [w, x, y, z]"),
            "target_twist_des": _vec(6, "desired target twist [v; w]"),
            "extra": {"type": "object", "description": "further scalars the loop reports"},
        },
    ),
    "/mjspace/momentum": _schema(
        "mjspace.Momentum",
        "Momentum validation: [P (kg m/s); L (N m s)] about the system centre of mass.",
        {
            "momentum_plant": _vec(6, "from MuJoCo"),
            "momentum_model": _vec(6, "analytical model at the plant's state"),
            "base_twist_pred": _vec(6, "predicted base twist -H_bc^-1 H_mc thetadot [v; w]"),
            "base_twist": _vec(6, "plant base twist [v; w], inertial frame"),
        },
    ),
}


def _clean(x: Any) -> Any:
    """JSON-safe copy: numpy to lists, non-finite floats to None."""
    if isinstance(x, dict):
        return {str(k): _clean(v) for k, v in x.items()}
    if isinstance(x, np.ndarray):
        return _clean(x.tolist())
    if isinstance(x, (list, tuple)):
        return [_clean(v) for v in x]
    if isinstance(x, (np.floating, float)):
        x = float(x)
        return x if math.isfinite(x) else None
    if isinstance(x, (np.integer,)):
        return int(x)
    if isinstance(x, (np.bool_,)):
        return bool(x)
    if x is None or isinstance(x, (str, int, bool)):
        return x
    return str(x)


def _dumps(obj: dict) -> bytes:
    """Exact (repr) floats; falls back to nulls for NaN/inf, which JSON cannot hold."""
    try:
        return json.dumps(obj, allow_nan=False, separators=(",", ":")).encode()
    except (ValueError, TypeError):
        return json.dumps(_clean(obj), allow_nan=False, separators=(",", ":")).encode()


def _l(x) -> list:
    """A numpy array (or array-like) as a list of Python numbers."""
    return x.tolist() if isinstance(x, np.ndarray) else np.asarray(x, dtype=float).tolist()


def _f(x) -> float | None:
    x = float(x)
    return x if math.isfinite(x) else None


# ----------------------------------------------------------------------------------------
# foxglove.FrameTransforms, serialised without building protobuf objects
# ----------------------------------------------------------------------------------------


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


class _TfEncoder:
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
                "update mjspace/recorders/mcap_recorder.py:_TfEncoder"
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


# ----------------------------------------------------------------------------------------
# The recorder
# ----------------------------------------------------------------------------------------


class McapRecorder(Recorder):
    """Writes ``run.mcap``: Foxglove /tf and /scene (Protobuf) plus four JSON channels.

    Parameters
    ----------
    path:
        File to write; ``None`` (default) means ``<ctx.out_dir>/run.mcap``. A relative
        path is taken relative to ``ctx.out_dir``.
    flush_every:
        Close the current zstd chunk and write it to disk every this many steps (> 0).
        A killed process loses at most this many steps. Default 100 (1 s at 10 ms).
    include_sites:
        Also publish named sites (end effectors, grasp frames) as /tf frames under their body.
    """

    def __init__(self, path: str | Path | None = None, flush_every: int = 100, include_sites: bool = True):
        if int(flush_every) < 1:
            raise MjspaceError(f"McapRecorder: flush_every must be >= 1 step, got {flush_every}")
        self.path_arg = None if path is None else Path(path)
        self.flush_every = int(flush_every)
        self.include_sites = include_sites
        self.path: Path | None = None
        self._file: BinaryIO | None = None
        self._writer = None
        self._finished = False
        self._since_flush = 0
        self.n_records = 0

    # -- open ------------------------------------------------------------------------------

    def open(self, ctx: RunContext) -> None:
        from mcap.writer import LIBRARY_IDENTIFIER, CompressionType, Writer

        out_dir = Path(ctx.out_dir)
        if self.path_arg is None:
            self.path = out_dir / MCAP_FILENAME
        else:
            self.path = self.path_arg if self.path_arg.is_absolute() else out_dir / self.path_arg
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self._file = open(self.path, "wb")
        except OSError as exc:
            raise MjspaceError(f"cannot create {self.path}: {exc.strerror or exc}") from exc
        # chunk_size is large on purpose: chunks close on flush_every, not on size.
        self._writer = w = Writer(self._file, chunk_size=64 * 1024 * 1024, compression=CompressionType.ZSTD)
        w.start(profile="", library=f"mjspace ({LIBRARY_IDENTIFIER})")
        self._finished = False
        model = ctx.model

        w.add_metadata("mjspace", {str(k): str(v) for k, v in ctx.metadata.items()})
        w.add_attachment(
            create_time=0, log_time=0, name="space_robot.xml", media_type="application/xml", data=ctx.mjcf_xml.encode()
        )
        w.add_attachment(
            create_time=0,
            log_time=0,
            name="scenario.toml",
            media_type="application/toml",
            data=ctx.scenario_toml.encode(),
        )

        self._setup_tf(model)
        self._channels = {}
        for topic, schema in _SCHEMAS.items():
            sid = w.register_schema(name=schema["title"], encoding="jsonschema", data=json.dumps(schema).encode())
            self._channels[topic] = w.register_channel(topic, message_encoding="json", schema_id=sid)
        self._write_scene(model)
        w.flush()  # the scene and the schemas reach the disk before the first step

    def _setup_tf(self, model) -> None:
        from foxglove_schemas_protobuf.FrameTransforms_pb2 import FrameTransforms
        from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate
        from mcap_protobuf.schema import build_file_descriptor_set

        w = self._writer
        self._names = body_names(model)
        tf_sid = w.register_schema(
            name="foxglove.FrameTransforms",
            encoding="protobuf",
            data=build_file_descriptor_set(FrameTransforms).SerializeToString(),
        )
        self._tf_ch = w.register_channel("/tf", message_encoding="protobuf", schema_id=tf_sid)
        sc_sid = w.register_schema(
            name="foxglove.SceneUpdate",
            encoding="protobuf",
            data=build_file_descriptor_set(SceneUpdate).SerializeToString(),
        )
        self._scene_ch = w.register_channel("/scene", message_encoding="protobuf", schema_id=sc_sid)

        frames = [("world", self._names[i]) for i in range(1, model.nbody)]
        sites = site_frames(model) if self.include_sites else []
        frames += [(self._names[bid], name) for name, bid, _p, _q in sites]
        self._tf = _TfEncoder(frames)
        self._tf_bodies = slice(0, model.nbody - 1)
        if sites:  # constant poses in their bodies
            self._tf.set(slice(model.nbody - 1, None), np.array([x[2] for x in sites]), np.array([x[3] for x in sites]))

    def _write_scene(self, model) -> None:
        from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate

        upd = SceneUpdate()
        by_body: dict[int, list[GeomShape]] = {}
        for s in model_shapes(model):
            by_body.setdefault(s.body_id, []).append(s)
        for bid in sorted(by_body):
            ent = upd.entities.add()
            ent.frame_id = self._names[bid]
            ent.id = self._names[bid]
            ent.frame_locked = True
            for s in by_body[bid]:
                _add_primitive(ent, s)
        self._writer.add_message(self._scene_ch, log_time=0, publish_time=0, sequence=0, data=upd.SerializeToString())

    # -- record ----------------------------------------------------------------------------

    def record(self, rec: StepRecord) -> None:
        w = self._writer
        if w is None or self._finished:
            raise MjspaceError("McapRecorder.record() called before open() or after close()")
        ns = int(round(rec.time * 1e9))
        seq = int(rec.step)
        tl = float(rec.time)
        step = seq

        # /tf
        self._tf.set(self._tf_bodies, np.asarray(rec.body_pos)[1:], np.asarray(rec.body_quat)[1:])
        w.add_message(self._tf_ch, log_time=ns, publish_time=ns, sequence=seq, data=self._tf.encode(ns))

        ch = self._channels
        base_twist = _l(rec.base_twist)
        w.add_message(
            ch["/mjspace/state"],
            log_time=ns,
            publish_time=ns,
            sequence=seq,
            data=_dumps(
                {
                    "step": step,
                    "time": tl,
                    "qpos": _l(rec.qpos),
                    "qvel": _l(rec.qvel),
                    "base_pos": _l(rec.base_pos),
                    "base_quat": _l(rec.base_quat),
                    "base_twist": base_twist,
                    "theta": _l(rec.theta),
                    "thetadot": _l(rec.thetadot),
                    "target_pos": _l(rec.target_pos),
                    "target_quat": _l(rec.target_quat),
                    "target_twist": _l(rec.target_twist),
                }
            ),
        )
        w.add_message(
            ch["/mjspace/command"],
            log_time=ns,
            publish_time=ns,
            sequence=seq,
            data=_dumps(
                {
                    "step": step,
                    "time": tl,
                    "command": _l(rec.command),
                    "controller": str(rec.controller),
                    "solver_status": str(rec.solver_status),
                    "solver_iterations": int(rec.solver_iterations),
                    "equality_miss": _f(rec.equality_miss),
                    "relaxed": bool(rec.relaxed),
                    "damping": _f(rec.damping),
                    "control_time": _f(rec.control_time),
                }
            ),
        )
        metrics = {
            "step": step,
            "time": tl,
            "mw": _f(rec.mw),
            "ms": _f(rec.ms),
            "track_err_pos": _f(rec.track_err_pos),
            "track_err_rot": _f(rec.track_err_rot),
            "weld_err_pos": _f(rec.weld_err_pos),
            "weld_err_rot": _f(rec.weld_err_rot),
            "target_pos_des": _l(rec.target_pos_des),
            "target_quat_des": _l(rec.target_quat_des),
            "target_twist_des": _l(rec.target_twist_des),
        }
        if rec.extra:
            metrics["extra"] = _clean(rec.extra)
        w.add_message(ch["/mjspace/metrics"], log_time=ns, publish_time=ns, sequence=seq, data=_dumps(metrics))
        w.add_message(
            ch["/mjspace/momentum"],
            log_time=ns,
            publish_time=ns,
            sequence=seq,
            data=_dumps(
                {
                    "step": step,
                    "time": tl,
                    "momentum_plant": _l(rec.momentum_plant),
                    "momentum_model": _l(rec.momentum_model),
                    "base_twist_pred": _l(rec.base_twist_pred),
                    "base_twist": base_twist,
                }
            ),
        )

        self.n_records += 1
        self._since_flush += 1
        if self._since_flush >= self.flush_every:
            try:
                w.flush()  # closes the chunk: it survives a crash from now on
            except OSError as exc:
                raise MjspaceError(f"writing {self.path} failed: {exc.strerror or exc}") from exc
            self._since_flush = 0

    # -- close -----------------------------------------------------------------------------

    def close(self, summary: dict | None) -> None:
        """Finish the file (summary section, indexes). Safe to call twice or after a failed open."""
        w, f = self._writer, self._file
        if w is None or self._finished:
            return
        self._finished = True
        try:
            try:
                if summary is not None:
                    data = json.dumps(_clean(summary), indent=2, allow_nan=False).encode()
                    w.add_attachment(
                        create_time=0, log_time=0, name="summary.json", media_type="application/json", data=data
                    )
            finally:
                try:
                    w.finish()
                except OSError as exc:
                    raise MjspaceError(f"finishing {self.path} failed: {exc.strerror or exc}") from exc
        finally:
            if f is not None:
                f.close()
            self._writer = None
            self._file = None


def _add_primitive(ent, s: GeomShape) -> None:
    """Append the Foxglove primitive(s) of one geom to a SceneEntity."""
    r, g, b, a = (float(v) for v in s.rgba)

    def put(prim, pos, quat):
        prim.pose.position.x, prim.pose.position.y, prim.pose.position.z = (float(v) for v in pos)
        o = prim.pose.orientation
        o.w, o.x, o.y, o.z = (float(v) for v in quat)
        c = prim.color
        c.r, c.g, c.b, c.a = r, g, b, a

    def sized(prim, sx, sy, sz):
        prim.size.x, prim.size.y, prim.size.z = float(sx), float(sy), float(sz)

    sz = s.size
    if s.kind == "box":
        p = ent.cubes.add()
        put(p, s.pos, s.quat)
        sized(p, 2 * sz[0], 2 * sz[1], 2 * sz[2])
    elif s.kind == "sphere":
        p = ent.spheres.add()
        put(p, s.pos, s.quat)
        sized(p, 2 * sz[0], 2 * sz[0], 2 * sz[0])
    elif s.kind == "ellipsoid":
        p = ent.spheres.add()
        put(p, s.pos, s.quat)
        sized(p, 2 * sz[0], 2 * sz[1], 2 * sz[2])
    elif s.kind in ("cylinder", "capsule"):
        rad, half = sz[0], sz[1]
        p = ent.cylinders.add()
        put(p, s.pos, s.quat)
        sized(p, 2 * rad, 2 * rad, 2 * half)
        p.bottom_scale = 1.0  # proto3 default 0 would draw a cone of zero width
        p.top_scale = 1.0
        if s.kind == "capsule":
            axis = _quat_rotate(s.quat, np.array([0.0, 0.0, half]))
            for sign in (1.0, -1.0):
                e = ent.spheres.add()
                put(e, s.pos + sign * axis, s.quat)
                sized(e, 2 * rad, 2 * rad, 2 * rad)
    elif s.kind == "mesh":
        p = ent.triangles.add()
        put(p, s.pos, s.quat)
        for v in s.vertices:
            q = p.points.add()
            q.x, q.y, q.z = (float(x) for x in v)
        p.indices.extend(int(i) for i in s.faces.ravel())
