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
from pathlib import Path
from typing import Any, BinaryIO

import numpy as np

from ..errors import MjspaceError
from ..model.lie import quat_to_mat
from .jsonsafe import json_safe
from .record import Recorder, RunContext, StepRecord
from .run_folder import MCAP, ROBOT_ATTACHMENT, SCENARIO, SUMMARY
from .scene import GeomShape, body_names, model_shapes, site_frames
from .tf_encoder import TfEncoder

__all__ = ["McapRecorder"]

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


def _dumps(obj: dict) -> bytes:
    """Exact (repr) floats; falls back to nulls for NaN/inf, which JSON cannot hold."""
    try:
        return json.dumps(obj, allow_nan=False, separators=(",", ":")).encode()
    except (ValueError, TypeError):
        return json.dumps(json_safe(obj), allow_nan=False, separators=(",", ":")).encode()


def _l(x) -> list:
    """A numpy array (or array-like) as a list of Python numbers."""
    return x.tolist() if isinstance(x, np.ndarray) else np.asarray(x, dtype=float).tolist()


def _f(x) -> float | None:
    x = float(x)
    return x if math.isfinite(x) else None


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
            self.path = out_dir / MCAP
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
            create_time=0, log_time=0, name=ROBOT_ATTACHMENT, media_type="application/xml", data=ctx.mjcf_xml.encode()
        )
        w.add_attachment(
            create_time=0,
            log_time=0,
            name=SCENARIO,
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
        self._tf = TfEncoder(frames)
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
        self._tf.set(self._tf_bodies, np.asarray(rec.body_pos)[1:], np.asarray(rec.body_quat)[1:])
        w.add_message(self._tf_ch, log_time=ns, publish_time=ns, sequence=seq, data=self._tf.encode(ns))
        for topic, msg in _messages(rec).items():
            w.add_message(self._channels[topic], log_time=ns, publish_time=ns, sequence=seq, data=_dumps(msg))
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
                    data = json.dumps(json_safe(summary), indent=2, allow_nan=False).encode()
                    w.add_attachment(create_time=0, log_time=0, name=SUMMARY, media_type="application/json", data=data)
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


def _messages(rec: StepRecord) -> dict[str, dict]:
    """The JSON messages of one step, by topic (schemas in _SCHEMAS)."""
    step, tl = int(rec.step), float(rec.time)
    base_twist = _l(rec.base_twist)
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
        metrics["extra"] = json_safe(rec.extra)
    return {
        "/mjspace/state": {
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
        },
        "/mjspace/command": {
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
        },
        "/mjspace/metrics": metrics,
        "/mjspace/momentum": {
            "step": step,
            "time": tl,
            "momentum_plant": _l(rec.momentum_plant),
            "momentum_model": _l(rec.momentum_model),
            "base_twist_pred": _l(rec.base_twist_pred),
            "base_twist": base_twist,
        },
    }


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
            axis = quat_to_mat(s.quat) @ np.array([0.0, 0.0, half])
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
