"""Rerun recorder: one ``run.rrd`` per run (Rerun SDK 0.41).

Entities (timelines ``sim_time`` (duration) and ``step`` (sequence); no wall-clock
``log_time``, so the same run gives the same data):

- ``world/robot/<body>/geom_<k>``  static Boxes3D / Capsules3D / Cylinders3D / Ellipsoids3D /
  Mesh3D from the MuJoCo geoms, in the body frame (body names are escaped, so a ``/``
  in a MuJoCo name does not nest the transforms);
- ``world/robot/<body>``           Transform3D (MuJoCo xpos and xquat) every step;
- ``world/target_path/desired``    static LineStrips3D of ``ctx.reference_path``;
- ``world/target_path/actual/<k>`` LineStrips3D of the target positions so far, in segments
  of 1000 points, each re-logged only while it grows, every 100 steps (``rerun_trail``: the
  log grows linearly with the run, not with its square);
- ``world/manipulability/linear_velocity``  the linear part of the target-velocity
  ellipsoid at the target, scaled by a stated factor (``docs/manipulability``);
- ``plots/...``                    Scalars: mw, ms, joint rates and commands (joint k of each arm
  in colour k), each group's rate limit once (``plots/joint_rates/<group>/limit``), momentum
  norms, tracking and weld errors, issue 15's limits (``plots/limits/...``: LIMIT_PLOTS);
- ``docs/run``                     static TextDocument: metadata, units, what the 3D lines are;
  ``docs/manipulability`` the ellipsoid's scale; ``docs/summary`` at close. One text view each.

The default blueprint (``rerun_blueprint``) is sent with the first step, the 3D view framed on
where base, arms and target start. ``spawn`` / ``connect`` also stream to a live viewer.

Cost: a ``log`` call costs tens of microseconds and there are about 45 entities, so a step
is only copied into numpy buffers, sent with one ``send_columns`` per entity (one chunk each)
every ``batch_steps`` steps or ``flush_seconds`` of wall time, then the stream is flushed. A
killed process loses at most the last batch; the file stays readable, without its footer.
The SDK keeps an index entry per chunk (about 3 KB) until the file closes and writes them
into the footer then, so memory grows with the number of chunks (README "Long runs": an
hour's records fed to this recorder alone peak 117 MB above its start at 1000 steps per
batch, 47 MB at 3000). Writing only the file, a batch is 3000 steps or 30 s of wall time,
whichever comes first; streaming to a viewer, 100 steps, so it lags by 1 s.

Quaternions: mjspace uses [w, x, y, z]; Rerun wants [x, y, z, w]; converted here only.
"""

from __future__ import annotations

import json
import math
import time
from pathlib import Path

import numpy as np

from ..errors import MjspaceError
from ..model.lie import mat_to_quat
from .jsonsafe import json_safe
from .record import Recorder, RunContext, StepRecord
from .rerun_blueprint import default_blueprint, group_limits
from .rerun_columns import (
    LIMIT_PLOTS,
    FastColumns,
    drawn_ellipsoids,
    linear_velocity_ellipsoid,
    nice_scale,
    rerun_shape,
    wxyz_to_xyzw,
)
from .rerun_sinks import grpc_url, sinks_for
from .rerun_trail import TRAIL_SEGMENT_POINTS, SegmentedTrail
from .run_folder import RRD
from .scene import body_names, model_shapes

__all__ = ["RerunRecorder", "body_entity", "joint_entity", "limit_entity", "ACTUAL_PATH"]

DESIRED_COLOR, ACTUAL_COLOR, LIMIT_COLOR = [80, 200, 120, 255], [220, 60, 60, 255], [200, 0, 0, 255]
# tab10: joint k of every arm gets colour k
_PALETTE = [
    [31, 119, 180],
    [255, 127, 14],
    [44, 160, 44],
    [214, 39, 40],
    [148, 103, 189],
    [140, 86, 75],
    [227, 119, 194],
]

ELLIPSOID_ENTITY = "world/manipulability/linear_velocity"
ACTUAL_PATH = "world/target_path/actual"  # the trail's segments are its children
FILE_BATCH_STEPS, LIVE_BATCH_STEPS = 3000, 100  # steps per batch: file only / streaming to a viewer
FLUSH_SECONDS, _CLOCK_EVERY = 30.0, 100  # [s] of wall time between batches at most; steps between looks
ELLIPSOID_TARGET_SIZE = 1.5  # [m] the auto scale draws the largest half axis at most this long
#   (0.6 to 1.5 m after 1-2-5 rounding: outside the 1 m target box, so it stays visible)
ELLIPSOID_MAX_DRAWN = 20.0  # [m] half axes beyond this (near-singular directions) are clipped

# plots/<name>: (entity, series names), one Scalars row per step, columns of _sc buffer
_SCALAR_PLOTS = [
    ("plots/manipulability/mw", ["m^w"]),
    ("plots/manipulability/ms", ["m^s"]),
    ("plots/tracking/position", ["|r_t - r_t^d| [m]"]),
    ("plots/tracking/rotation", ["|log(R_t^d R_t^T)| [rad]"]),
    ("plots/weld/position", ["max weld position error [m]"]),
    ("plots/weld/rotation", ["max weld rotation error [rad]"]),
    ("plots/momentum/linear", ["|P| plant [kg m/s]", "|P| model", "|P plant - P model|"]),
    ("plots/momentum/angular", ["|L| plant [N m s]", "|L| model", "|L plant - L model|"]),
]


def _escape_path(name: str, split: bool) -> str:
    import rerun as rr

    if not split:
        return rr.escape_entity_path_part(name)
    return "/".join(rr.escape_entity_path_part(p) for p in name.split("/") if p)


def body_entity(name: str) -> str:
    """Entity path of a body's transform: ``world/robot/<escaped body name>``."""
    return "world/robot/" + _escape_path(name, split=False)


def limit_entity(group: str) -> str:
    """Entity of a joint group's rate-limit lines: ``plots/joint_rates/<group>/limit``."""
    return _group_plot(group) + "/limit"


def _group_plot(group: str) -> str:
    return "plots/joint_rates/" + _escape_path(group, split=True) if group else "plots/joint_rates"


def joint_entity(name: str) -> str:
    """Entity path of a joint's rate plot: ``plots/joint_rates/<joint name>`` (``/`` nests)."""
    return "plots/joint_rates/" + _escape_path(name, split=True)


class RerunRecorder(Recorder):
    """Writes ``run.rrd`` for the Rerun viewer.

    Parameters
    ----------
    path:
        File to write; ``None`` (default) means ``<ctx.out_dir>/run.rrd``; a relative path is
        taken relative to ``ctx.out_dir``.
    batch_steps:
        Steps buffered before they are sent and the file flushed (> 0). ``None``: 3000, or 100
        with ``spawn`` or ``connect`` (FILE_BATCH_STEPS, LIVE_BATCH_STEPS).
    flush_seconds:
        Wall time [s] after which the buffered steps go out in a batch not yet full (looked at
        every 100 steps; > 0): a killed process loses at most this long or one batch.
    recording_id:
        Rerun recording id. ``None``: ``ctx.metadata["run_name"]`` (or ``"run"``,
        ``"name"``), else the output folder's name: the same run gets the same id.
    ellipsoid_scale:
        Drawn length [m] of 1 m/s in the velocity ellipsoid. ``None``: chosen at the first
        step from the 1-2-5 series so the largest half axis is at most 1.5 m; the factor is
        written in ``docs/manipulability`` and in the ellipsoid's label.
    application_id:
        Rerun application id (default ``"mjspace"``).
    spawn:
        Also start a Rerun viewer and stream the run to it while it runs (the .rrd is still written).
    connect:
        Also stream to the viewer at this gRPC address (``HOST:PORT`` or ``rerun+http://HOST:PORT/proxy``).
    trail_points:
        Points per segment of the drawn target path (``rerun_trail``).
    trail_every:
        The drawn path is brought up to date every this many steps (sent with the batch, one
        row per update), so it does not lag the robot by a whole batch.
    """

    def __init__(
        self,
        path: str | Path | None = None,
        batch_steps: int | None = None,
        flush_seconds: float = FLUSH_SECONDS,
        recording_id: str | None = None,
        ellipsoid_scale: float | None = None,
        application_id: str = "mjspace",
        spawn: bool = False,
        connect: str | None = None,
        trail_points: int = TRAIL_SEGMENT_POINTS,
        trail_every: int = 100,
    ):
        if batch_steps is None:
            batch_steps = LIVE_BATCH_STEPS if (spawn or connect is not None) else FILE_BATCH_STEPS
        if int(batch_steps) < 1:
            raise MjspaceError(f"RerunRecorder: batch_steps must be >= 1 step, got {batch_steps}")
        if not (flush_seconds > 0):
            raise MjspaceError(f"RerunRecorder: flush_seconds must be > 0 [s], got {flush_seconds}")
        if ellipsoid_scale is not None and not (ellipsoid_scale > 0 and math.isfinite(ellipsoid_scale)):
            raise MjspaceError(
                f"RerunRecorder: ellipsoid_scale must be a finite number > 0 [m per m/s], got {ellipsoid_scale}"
            )
        self.path_arg = None if path is None else Path(path)
        self.batch_steps = int(batch_steps)
        self.flush_seconds = float(flush_seconds)
        self.recording_id = recording_id
        self.ellipsoid_scale = ellipsoid_scale
        self.application_id = application_id
        self.spawn = bool(spawn)
        self.connect = None if connect is None else grpc_url(connect)
        self.trail_points = int(trail_points)
        self.trail_every = max(1, int(trail_every))
        self.path: Path | None = None
        self._rec = None
        self._closed = False
        self.n_records = 0
        self.scale_used: float | None = None  # the ellipsoid scale of the current run [m per m/s]

    # -- open ------------------------------------------------------------------------------

    def open(self, ctx: RunContext) -> None:
        import rerun as rr

        out_dir = Path(ctx.out_dir)
        if self.path_arg is None:
            self.path = out_dir / RRD
        else:
            self.path = self.path_arg if self.path_arg.is_absolute() else out_dir / self.path_arg
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise MjspaceError(f"cannot create {self.path.parent}: {exc.strerror or exc}") from exc

        meta = ctx.metadata or {}
        run_name = meta.get("run_name") or meta.get("run") or meta.get("name") or out_dir.name or "mjspace-run"
        self.run_name = str(run_name)
        rid = self.recording_id or self.run_name
        model = ctx.model
        self._model = model
        self._names = body_names(model)
        self._shapes = model_shapes(model)
        self._joint_names = list(ctx.joint_names)
        self._rate_limit = np.broadcast_to(np.asarray(ctx.rate_limit, dtype=float), (len(self._joint_names),)).copy()

        # send_properties=False: the default properties carry the wall-clock start time.
        rec = rr.RecordingStream(self.application_id, recording_id=rid, send_properties=False)
        if hasattr(rec, "set_log_time_enabled"):
            rec.set_log_time_enabled(False)
        rec.set_sinks(*sinks_for(self.path, self.spawn, self.connect))
        self._rec = rec
        self._closed = False
        rec.send_recording_name(self.run_name)

        self._log_static(rec, ctx)
        self.scale_used = self.ellipsoid_scale  # None: chosen at the first step
        if self.scale_used is not None:
            self._log_ellipsoid_static(self.scale_used)

        self._allocate()
        rec.flush()

    def _log_static(self, rec, ctx: RunContext) -> None:
        """What does not change over the run: axes, the robot's geometry, the desired path, plot styles, docs."""
        import rerun as rr

        rec.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
        self._log_robot(rec)
        if ctx.reference_path is not None and len(ctx.reference_path) > 1:
            rec.log(
                "world/target_path/desired",
                rr.LineStrips3D(
                    [np.asarray(ctx.reference_path, dtype=float)],
                    radii=0.006,
                    colors=[DESIRED_COLOR],
                    labels=["desired target path"],
                    show_labels=False,
                ),
                static=True,
            )
        for path, names in [*_SCALAR_PLOTS, *((p, [name]) for p, _title, name, _field in LIMIT_PLOTS)]:
            rec.log(path, rr.SeriesLines(names=names), static=True)
        for j, name in enumerate(self._joint_names):
            c = _PALETTE[j % 7]  # joint k of each arm: one colour in every group
            rec.log(
                joint_entity(name),
                rr.SeriesLines(names=[name, f"{name} command"], colors=[c, [*c, 110]], widths=[1.8, 1.0]),
                static=True,
            )
        self._limits = group_limits(self._joint_names, self._rate_limit)
        for group, values in self._limits.items():
            n = 2 * len(values)
            names = [f"{sign}{v:g} rad/s limit" for v in values for sign in "+-"]
            rec.log(
                limit_entity(group),
                rr.SeriesLines(names=names, colors=[LIMIT_COLOR] * n, widths=[1.2] * n),
                static=True,
            )
        rec.log("docs/run", rr.TextDocument(self._doc(ctx), media_type=rr.MediaType.MARKDOWN), static=True)

    def _allocate(self) -> None:
        """The per-batch buffers, one row per buffered step."""
        B, n = self.batch_steps, len(self._joint_names)
        self._cols = FastColumns()
        self._blueprint_sent = False
        self._i = 0
        self._sent_at = time.monotonic()  # wall clock of the last batch [s]
        self._t = np.zeros(B)
        self._stepbuf = np.zeros(B, dtype=np.int64)
        self._pos = np.zeros((B, len(self._moving), 3))
        self._quat = np.zeros((B, len(self._moving), 4))
        self._sc = np.zeros((B, 6))  # mw, ms, track p, track r, weld p, weld r
        self._mom = np.zeros((B, 2, 6))  # plant, model
        self._lim = np.zeros((B, len(LIMIT_PLOTS)))
        self._rates = np.zeros((B, n))
        self._cmd = np.zeros((B, n))
        self._M = np.zeros((B, 6, 6))
        self._tpos = np.zeros((B, 3))
        self._trail = SegmentedTrail(ACTUAL_PATH, self.trail_points)
        self.n_records = 0

    def _log_robot(self, rec) -> None:
        import rerun as rr

        solid = rr.components.FillMode.Solid
        moving = []
        for s in self._shapes:
            if s.body_id != 0 and s.body_id not in moving:
                moving.append(s.body_id)
        self._moving = moving  # bodies that carry geoms get a transform each step
        for s in self._shapes:
            path = f"{body_entity(self._names[s.body_id])}/geom_{s.geom_id}"
            rec.log(path, rerun_shape(s, solid), static=True)

    def _doc(self, ctx: RunContext) -> str:
        lines = [
            f"# mjspace run `{self.run_name}`",
            "",
            "Quaternions in the MCAP/JSON are [w, x, y, z]; Rerun's are [x, y, z, w]. "
            "Timelines: `sim_time` (simulation time), `step` (control step).",
            "",
            "3D view: green line = desired target path, red line = actual target path, orange wireframe = "
            "the target's linear-velocity manipulability ellipsoid (scale in `manipulability`).",
            "",
            "| key | value |",
            "|---|---|",
        ]
        for k, v in (ctx.metadata or {}).items():
            lines.append(f"| {k} | {str(v).replace('|', '/')} |")
        return "\n".join(lines)

    # -- record ----------------------------------------------------------------------------

    def record(self, rec: StepRecord) -> None:
        if self._rec is None or self._closed:
            raise MjspaceError("RerunRecorder.record() called before open() or after close()")
        i = self._i
        self._t[i] = rec.time
        self._stepbuf[i] = rec.step
        bp = np.asarray(rec.body_pos)
        bq = np.asarray(rec.body_quat)
        self._pos[i] = bp[self._moving]
        self._quat[i] = bq[self._moving]
        sc = self._sc[i]
        sc[0], sc[1], sc[2], sc[3], sc[4], sc[5] = (
            rec.mw,
            rec.ms,
            rec.track_err_pos,
            rec.track_err_rot,
            rec.weld_err_pos,
            rec.weld_err_rot,
        )
        self._mom[i, 0] = rec.momentum_plant
        self._mom[i, 1] = rec.momentum_model
        self._lim[i] = [getattr(rec, f) for *_, f in LIMIT_PLOTS]
        self._rates[i] = rec.thetadot
        self._cmd[i] = rec.command
        self._M[i] = rec.manip_matrix
        self._tpos[i] = rec.target_pos
        self._trail.add(rec.target_pos)
        if self.scale_used is None:
            self.scale_used = self._auto_scale(rec.manip_matrix)
        if not self._blueprint_sent:  # framed on the first state: base, arms and target where they start
            bp_ = default_blueprint(list(self._limits), _group_plot, bp[1:])
            self._rec.send_blueprint(bp_, make_active=True, make_default=True)
            self._blueprint_sent = True
        self._i = i + 1
        self.n_records += 1
        if self.n_records % self.trail_every == 0:
            self._trail.snapshot(rec.step, rec.time)
        if self._i == self.batch_steps or (
            self._i % _CLOCK_EVERY == 0 and time.monotonic() - self._sent_at >= self.flush_seconds
        ):
            self._send()

    def _auto_scale(self, M) -> float:
        try:
            half, _ = linear_velocity_ellipsoid(M)
            h = float(np.max(half[np.isfinite(half)])) if np.any(np.isfinite(half)) else 0.0
        except (np.linalg.LinAlgError, ValueError):
            h = 0.0
        scale = nice_scale(ELLIPSOID_TARGET_SIZE / h) if h > 0 and math.isfinite(h) else 1.0
        self._log_ellipsoid_static(scale)
        return scale

    def _log_ellipsoid_static(self, scale: float) -> None:
        import rerun as rr

        label = f"v-ellipsoid: 1 m/s drawn as {scale:g} m"
        self._rec.log(
            ELLIPSOID_ENTITY,
            rr.Ellipsoids3D.from_fields(
                colors=[[255, 170, 0, 255]],
                labels=[label],
                fill_mode=rr.components.FillMode.MajorWireframe,
                line_radii=[0.004],
            ),
            static=True,
        )
        self._rec.log(
            "docs/manipulability",
            rr.TextDocument(
                "Linear-velocity manipulability ellipsoid of the target, drawn at the target position.\n\n"
                "With M the 6x6 matrix of the target-velocity ellipsoid x^T M x <= 1 (x = [v; w], inertial "
                "frame) and the angular velocity left free, the reachable linear velocities satisfy "
                "v^T S v <= 1 with S = M_vv - M_vw M_ww^-1 M_wv. Half axes 1/sqrt(eig S) [m/s], axes = "
                f"eigenvectors of S.\n\n**Scale: 1 m/s is drawn as {scale:g} m** (half axes clipped at "
                f"{ELLIPSOID_MAX_DRAWN:g} m).",
                media_type=rr.MediaType.MARKDOWN,
            ),
            static=True,
        )

    def _send(self) -> None:
        import rerun as rr

        n = self._i
        if n == 0:
            return
        rec, cols = self._rec, self._cols
        ns = np.round(self._t[:n] * 1e9).astype(np.int64)
        idx = [
            rr.TimeColumn("step", sequence=self._stepbuf[:n].copy()),
            rr.TimeColumn("sim_time", duration=ns.astype("timedelta64[ns]")),
        ]
        T3, S, E = rr.Transform3D, rr.Scalars, rr.Ellipsoids3D

        for j, bid in enumerate(self._moving):
            rec.send_columns(
                body_entity(self._names[bid]),
                indexes=idx,
                columns=[
                    cols.column(T3, "translation", self._pos[:n, j]),
                    cols.column(T3, "quaternion", wxyz_to_xyzw(self._quat[:n, j])),
                ],
            )

        sc = self._sc[:n]
        for c, (path, _names) in enumerate(_SCALAR_PLOTS[:6]):
            rec.send_columns(path, indexes=idx, columns=[cols.column(S, "scalars", sc[:, c : c + 1])])
        mp, mm = self._mom[:n, 0], self._mom[:n, 1]
        for path, sl in ((_SCALAR_PLOTS[6][0], slice(0, 3)), (_SCALAR_PLOTS[7][0], slice(3, 6))):
            vals = np.stack(
                [
                    np.linalg.norm(mp[:, sl], axis=1),
                    np.linalg.norm(mm[:, sl], axis=1),
                    np.linalg.norm(mp[:, sl] - mm[:, sl], axis=1),
                ],
                axis=1,
            )
            rec.send_columns(path, indexes=idx, columns=[cols.column(S, "scalars", vals)])
        for c, (path, *_) in enumerate(LIMIT_PLOTS):
            rec.send_columns(path, indexes=idx, columns=[cols.column(S, "scalars", self._lim[:n, c : c + 1])])

        for j, name in enumerate(self._joint_names):
            vals = np.stack([self._rates[:n, j], self._cmd[:n, j]], axis=1)
            rec.send_columns(joint_entity(name), indexes=idx, columns=[cols.column(S, "scalars", vals)])
        for group, values in self._limits.items():  # each limit once per plot
            vals = np.repeat(np.ravel([[v, -v] for v in values])[None], n, axis=0)
            rec.send_columns(limit_entity(group), indexes=idx, columns=[cols.column(S, "scalars", vals)])

        half, R = drawn_ellipsoids(self._M[:n], self.scale_used, ELLIPSOID_MAX_DRAWN)
        rec.send_columns(
            ELLIPSOID_ENTITY,
            indexes=idx,
            columns=[
                cols.column(E, "half_sizes", half),
                cols.column(E, "centers", self._tpos[:n]),
                cols.column(E, "quaternions", mat_to_quat(R)[:, [1, 2, 3, 0]]),
            ],
        )

        self._trail.snapshot(int(self._stepbuf[n - 1]), float(self._t[n - 1]))
        self._trail.send(rec, ACTUAL_COLOR)
        self._i = 0
        rec.flush()
        self._sent_at = time.monotonic()

    # -- close -----------------------------------------------------------------------------

    def close(self, summary: dict | None) -> None:
        """Send the last partial batch, the summary (``docs/summary``), flush and close the file."""
        import rerun as rr

        rec = self._rec
        if rec is None or self._closed:
            return
        self._closed = True
        try:
            try:
                self._send()
                if summary is not None:
                    text = "```json\n" + json.dumps(json_safe(summary), indent=2, allow_nan=False) + "\n```"
                    rec.log("docs/summary", rr.TextDocument(text, media_type=rr.MediaType.MARKDOWN), static=True)
            finally:
                rec.flush()
        finally:
            rec.disconnect()  # closes the file sink: writes the footer
            self._rec = None
