"""MCAP recorder: one ``run.mcap`` per run, for Foxglove (file or live) and Rerun's MCAP importer.

Written with Foxglove's SDK (``foxglove-sdk``): one SDK context per run feeds its MCAP writer
and, with ``live=``, a WebSocket server Foxglove connects to while the run goes on.

Channels (log_time = sim time in ns; each channel's sequence counts its messages from 1):

- ``/tf``      ``foxglove.FrameTransforms`` (Protobuf): the kinematic tree, each body's pose
  in its parent body (``world`` for the free base and target) and every named site under
  its body (``mjspace.recorders.tf_tree``).
- ``/scene``   ``foxglove.SceneUpdate`` (Protobuf), once at log_time 0: one entity per body,
  ``frame_id`` = body name, frame-locked, holding the body's MuJoCo geoms.
- ``/mjspace/state``, ``/mjspace/command``, ``/mjspace/metrics``, ``/mjspace/momentum``: JSON
  with jsonschema schemas derived from the step record (``mjspace.recorders.channels``:
  which field goes where, and how NaN and inf are left out and named in ``nonfinite``).
  ``/mjspace/command`` also carries ``thetadot_max_abs``, ``command_max_abs`` and
  ``rate_limit`` (largest plant joint rate, largest command, largest limit [rad/s]) for
  the layout's limit plot.

Attachments: the MJCF (``space_robot.xml``), the scenario (``scenario.toml``) and, at close,
the run summary (``summary.json``). Metadata record ``mjspace`` = ``ctx.metadata``. Beside
the file: ``foxglove_layout.json`` (``mjspace.recorders.foxglove_layout``).

Crash safety: the current chunk is closed and written every ``flush_every`` steps, so a
process killed mid-run leaves every completed chunk readable by a non-seeking reader.
``close()`` writes the summary section; without it a seeking reader refuses the file.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import MjspaceError
from ..model.lie import quat_to_mat
from .channels import JsonChannel, json_channels
from .foxglove_layout import write_layout
from .jsonsafe import json_safe
from .record import Recorder, RunContext, StepRecord
from .run_folder import LAYOUT, MCAP, ROBOT_ATTACHMENT, SUMMARY
from .scene import GeomShape, model_shapes
from .tf_encoder import TfEncoder
from .tf_tree import TfTree

__all__ = ["McapRecorder", "LiveServer"]


@dataclass
class LiveServer:
    """Where ``McapRecorder`` serves the run live (Foxglove's WebSocket protocol).

    host, port: the address to bind (port 0 picks a free one; ``port_bound`` tells which).
    announce: called with the server's ws:// URL once it listens (the CLI prints it).
    """

    host: str = "127.0.0.1"
    port: int = 8765
    port_bound: int | None = None
    announce: Callable[[str], None] | None = None


class McapRecorder(Recorder):
    """Writes ``run.mcap`` (Foxglove /tf and /scene, four JSON channels) and its layout file.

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
    live:
        Also serve every message over Foxglove's WebSocket protocol while the run goes on.
    """

    def __init__(
        self,
        path: str | Path | None = None,
        flush_every: int = 100,
        include_sites: bool = True,
        live: LiveServer | None = None,
    ):
        if int(flush_every) < 1:
            raise MjspaceError(f"McapRecorder: flush_every must be >= 1 step, got {flush_every}")
        self.path_arg = None if path is None else Path(path)
        self.flush_every = int(flush_every)
        self.include_sites = include_sites
        self.live = live
        self.path: Path | None = None
        self._writer = None
        self._server = None
        self._finished = False
        self._since_flush = 0
        self.n_records = 0

    # -- open ------------------------------------------------------------------------------

    def open(self, ctx: RunContext) -> None:
        import foxglove
        import foxglove.layouts  # noqa: F401 - used at the first record; its import (~40 ms) is not the loop's
        from foxglove.mcap import MCAPCompression, MCAPWriteOptions

        out_dir = Path(ctx.out_dir)
        if self.path_arg is None:
            self.path = out_dir / MCAP
        else:
            self.path = self.path_arg if self.path_arg.is_absolute() else out_dir / self.path_arg
        self._fg = fg = foxglove.Context()
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            # chunk_size None: chunks close on flush_every, not on size. zstd at level 1: the
            # SDK's default level (3) takes about twice the CPU (35 against 17 us a step for the
            # circle, measured) for a file 0.03 % smaller. compression_threads=0: no helper
            # threads (as fast here), and the chunks' bytes do not depend on the core count.
            options = MCAPWriteOptions(
                compression=MCAPCompression.Zstd,
                compression_level=1,
                compression_threads=0,
                profile="",
                chunk_size=None,
            )
            self._writer = w = foxglove.open_mcap(self.path, allow_overwrite=True, context=fg, writer_options=options)
        except (OSError, RuntimeError) as exc:  # the SDK reports I/O problems as its own errors
            raise MjspaceError(f"cannot create {self.path}: {exc}") from exc
        self._finished = False
        model = ctx.model
        w.write_metadata("mjspace", {str(k): str(v) for k, v in ctx.metadata.items()})
        w.attach(
            log_time=0, create_time=0, name=ROBOT_ATTACHMENT, media_type="application/xml", data=ctx.mjcf_xml.encode()
        )
        w.attach(
            log_time=0,
            create_time=0,
            name="scenario.toml",
            media_type="application/toml",
            data=ctx.scenario_toml.encode(),
        )
        if self.live is not None:
            try:
                self._server = foxglove.start_server(
                    name=f"mjspace {ctx.metadata.get('run_name', '')}".strip(),
                    host=self.live.host,
                    port=self.live.port,
                    context=fg,
                )
            except RuntimeError as exc:
                raise MjspaceError(f"cannot serve the run live on {self.live.host}:{self.live.port}: {exc}") from exc
            self.live.port_bound = int(self._server.port)
            if self.live.announce is not None:
                self.live.announce(f"ws://{self.live.host}:{self.live.port_bound}")

        self._open_tf(model)
        from foxglove.channels import SceneUpdateChannel
        from foxglove.messages import FrameTransforms

        self._tf_ch = foxglove.Channel(
            "/tf", schema=FrameTransforms.get_schema(), message_encoding="protobuf", context=fg
        )
        # foxglove.Channel.log only picks the bytes branch before calling its BaseChannel's log
        # (the SDK's Rust side): called directly, 1.5 us less per message
        self._tf_log = self._tf_ch.base.log
        self._scene_ch = SceneUpdateChannel("/scene", context=fg)
        self._scene_ch.log(_scene(model, self._tree), log_time=0)
        self._rate_limit = float(np.max(ctx.rate_limit)) if np.size(ctx.rate_limit) else math.nan
        self._json: list[tuple[JsonChannel, Any]] | None = None  # at the first record: schemas follow its values
        self._ctx = ctx
        w.flush()  # the scene reaches the disk before the first step

    def _open_tf(self, model) -> None:
        """The /tf tree and encoder; the body poses are written straight into the encoder's."""
        self._tree = TfTree(model, self.include_sites)
        self._tf = TfEncoder(self._tree.frames)
        nb = model.nbody - 1
        self._tf_bodies = (self._tf.pos[:nb], self._tf.quat[:nb])
        if self._tree.compiled or self._tf.compiled:
            # the kernels loaded from numba's cache (or compiled) now, not at the run's first step;
            # then LLVM's pages dropped again, as the compiled evaluator's warm_up does (about 60 MB)
            from ..model.compiled_pages import release_llvm_pages

            self._tree.body_poses(np.zeros((nb + 1, 3)), np.zeros((nb + 1, 4)), out=self._tf_bodies)
            self._tf.encode(0)
            release_llvm_pages()
        if len(self._tree.frames) > nb:  # sites: constant poses in their bodies
            self._tf.set(slice(nb, None), self._tree.site_pos, self._tree.site_quat)

    def _open_json(self, first: StepRecord) -> None:
        import foxglove

        lim = self._rate_limit
        num = {"type": "number"}
        derived = {
            "/mjspace/command": [
                (
                    "thetadot_max_abs",
                    {**num, "description": "max_j |thetadot_j| [rad/s] (plant)"},
                    lambda r: _max_abs(r.thetadot),
                ),
                (
                    "command_max_abs",
                    {**num, "description": "max_j |command_j| [rad/s]"},
                    lambda r: _max_abs(r.command),
                ),
                ("rate_limit", {**num, "description": "largest joint-rate limit [rad/s]"}, lambda r: lim),
            ]
        }
        self._json = []
        for jc in json_channels(first, derived):
            schema = foxglove.Schema(name=jc.schema_name, encoding="jsonschema", data=json.dumps(jc.schema).encode())
            ch = foxglove.Channel(jc.topic, schema=schema, message_encoding="json", context=self._fg)
            self._json.append((jc, ch))
        self._json_log = [(jc.encode, ch.base.log) for jc, ch in self._json]
        write_layout(self.path.parent / LAYOUT, list(self._ctx.joint_names), np.asarray(first.body_pos)[1:])

    # -- record ----------------------------------------------------------------------------

    def record(self, rec: StepRecord) -> None:
        if self._writer is None or self._finished:
            raise MjspaceError("McapRecorder.record() called before open() or after close()")
        if self._json is None:
            self._open_json(rec)
        ns = int(round(rec.time * 1e9))
        self._tree.body_poses(rec.body_pos, rec.body_quat, out=self._tf_bodies)
        self._tf_log(self._tf.encode(ns), ns)
        for encode, log in self._json_log:
            log(encode(rec), ns)
        self.n_records += 1
        self._since_flush += 1
        if self._since_flush >= self.flush_every:
            try:
                self._writer.flush()  # closes the chunk: it survives a crash from now on
            except (OSError, RuntimeError) as exc:
                raise MjspaceError(f"writing {self.path} failed: {exc}") from exc
            self._since_flush = 0

    # -- close -----------------------------------------------------------------------------

    def close(self, summary: dict | None) -> None:
        """Finish the file (summary section, indexes). Safe to call twice or after a failed open."""
        w = self._writer
        if w is None or self._finished:
            return
        self._finished = True
        try:
            if summary is not None:
                data = json.dumps(json_safe(summary), indent=2, allow_nan=False).encode()
                w.attach(log_time=0, create_time=0, name=SUMMARY, media_type="application/json", data=data)
        finally:
            try:
                w.close()
            except (OSError, RuntimeError) as exc:
                raise MjspaceError(f"finishing {self.path} failed: {exc}") from exc
            finally:
                if self._server is not None:
                    self._server.stop()
                    self._server = None
                self._writer = None


def _max_abs(a: np.ndarray) -> float:
    """np.max(np.abs(a), initial=0.0) on Python floats (exact either way: a maximum rounds
    nothing), NaN if an element is NaN, as numpy says; a fifth of numpy's per-call cost."""
    vals = np.asarray(a, dtype=float).ravel().tolist()
    if any(map(math.isnan, vals)):
        return math.nan
    return max([0.0, *map(abs, vals)])


def _scene(model, tree: TfTree):
    """foxglove.SceneUpdate: one frame-locked entity per body holding its geoms."""
    from foxglove.messages import SceneEntity, SceneUpdate

    names = [child for _p, child in tree.frames[: model.nbody - 1]]
    by_body: dict[int, list[GeomShape]] = {}
    for s in model_shapes(model):
        by_body.setdefault(s.body_id, []).append(s)
    entities = []
    for bid in sorted(by_body):
        name = names[bid - 1] if bid > 0 else "world"
        prims: dict[str, list] = {"cubes": [], "spheres": [], "cylinders": [], "triangles": []}
        for s in by_body[bid]:
            _add_primitive(prims, s)
        entities.append(SceneEntity(frame_id=name, id=name, frame_locked=True, **prims))
    return SceneUpdate(entities=entities)


def _add_primitive(prims: dict[str, list], s: GeomShape) -> None:
    """Append the Foxglove primitive(s) of one geom (capsule = cylinder + two spheres)."""
    from foxglove.messages import (
        Color,
        CubePrimitive,
        CylinderPrimitive,
        Point3,
        Pose,
        Quaternion,
        SpherePrimitive,
        TriangleListPrimitive,
        Vector3,
    )

    r, g, b, a = (float(v) for v in s.rgba)
    color = Color(r=r, g=g, b=b, a=a)

    def pose(pos, quat):
        return Pose(
            position=Vector3(x=float(pos[0]), y=float(pos[1]), z=float(pos[2])),
            orientation=Quaternion(w=float(quat[0]), x=float(quat[1]), y=float(quat[2]), z=float(quat[3])),
        )

    def vec(x, y, z):
        return Vector3(x=float(x), y=float(y), z=float(z))

    sz = s.size
    if s.kind == "box":
        prims["cubes"].append(CubePrimitive(pose=pose(s.pos, s.quat), size=vec(*(2 * sz[:3])), color=color))
    elif s.kind in ("sphere", "ellipsoid"):
        size = vec(2 * sz[0], 2 * sz[0], 2 * sz[0]) if s.kind == "sphere" else vec(*(2 * sz[:3]))
        prims["spheres"].append(SpherePrimitive(pose=pose(s.pos, s.quat), size=size, color=color))
    elif s.kind in ("cylinder", "capsule"):
        rad, half = sz[0], sz[1]
        # bottom/top scale 1: the proto3 default 0 would draw a cone of zero width
        prims["cylinders"].append(
            CylinderPrimitive(
                pose=pose(s.pos, s.quat),
                size=vec(2 * rad, 2 * rad, 2 * half),
                bottom_scale=1.0,
                top_scale=1.0,
                color=color,
            )
        )
        if s.kind == "capsule":
            axis = quat_to_mat(s.quat) @ np.array([0.0, 0.0, half])
            for sign in (1.0, -1.0):
                prims["spheres"].append(
                    SpherePrimitive(
                        pose=pose(s.pos + sign * axis, s.quat), size=vec(2 * rad, 2 * rad, 2 * rad), color=color
                    )
                )
    elif s.kind == "mesh":
        prims["triangles"].append(
            TriangleListPrimitive(
                pose=pose(s.pos, s.quat),
                color=color,
                points=[Point3(x=float(v[0]), y=float(v[1]), z=float(v[2])) for v in s.vertices],
                indices=[int(i) for i in s.faces.ravel()],
            )
        )
