"""The recorders against the real model, read back by each format's own readers (no mocks).

- MCAP: counts per channel, schema names, exact JSON round trip, Protobuf /tf and /scene
  decoded by mcap_protobuf, attachments and metadata; Rerun's own MCAP importer turns /tf
  into Transform3D rows.
- Rerun: entity paths, row counts, timelines (no wall clock), the ellipsoid maths.
- Crash safety: a writer process SIGKILLed before close() leaves both files readable.
- ``mjspace inspect``'s report, and its errors.
"""

from __future__ import annotations

import io
import json
import math
import os
import signal
import subprocess
import sys
from collections import Counter
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))
import mcap_protobuf.decoder  # noqa: E402
import rerun as rr  # noqa: E402
from _records import ROOT, make_context, make_records, model  # noqa: E402
from mcap.exceptions import McapError  # noqa: E402
from mcap.reader import make_reader  # noqa: E402
from rerun.chunk import RrdReader  # noqa: E402

from mjspace.errors import MjspaceError  # noqa: E402
from mjspace.model.lie import quat_to_mat  # noqa: E402
from mjspace.recorders import McapRecorder, RerunRecorder  # noqa: E402
from mjspace.recorders.inspect import inspect, inspect_report  # noqa: E402
from mjspace.recorders.rerun_columns import FastColumns, linear_velocity_ellipsoid, nice_scale  # noqa: E402
from mjspace.recorders.rerun_recorder import ELLIPSOID_ENTITY, body_entity, joint_entity, limit_entity  # noqa: E402
from mjspace.recorders.scene import body_names, model_shapes, site_frames  # noqa: E402
from mjspace.sim.logread import read_mcap  # noqa: E402

N_STEPS = 60
JSON_TOPICS = ("/mjspace/state", "/mjspace/command", "/mjspace/metrics", "/mjspace/momentum")
SUMMARY = {"ended": "completed", "steps": N_STEPS, "metrics": {"mw_min": 0.125, "track_err_pos_max": 1e-3},
           "nan_value": float("nan")}


@pytest.fixture(scope="module")
def records():
    return make_records(N_STEPS)


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory, records):
    """One run written by both recorders (flush/batch smaller than the run, not dividing it)."""
    out = tmp_path_factory.mktemp("run")
    ctx = make_context(out)
    recs = [McapRecorder(flush_every=25), RerunRecorder(batch_steps=25)]
    for r in recs:
        r.open(ctx)
    try:
        for rec in records:
            for r in recs:
                r.record(rec)
    finally:
        for r in recs:
            r.close(SUMMARY)
    (out / "summary.json").write_text(json.dumps({"ended": "completed", "mw_min": 0.125}))
    return out


def _decoded(path: Path):
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[mcap_protobuf.decoder.DecoderFactory()])
        out = []
        for schema, channel, message, decoded in reader.iter_decoded_messages(
            topics=["/tf", "/scene"], log_time_order=False
        ):
            out.append((schema.name, channel.topic, message, decoded))
        return out


def _json_messages(path: Path, topic: str):
    with open(path, "rb") as f:
        reader = make_reader(f)
        return [(m, json.loads(m.data)) for _s, _c, m in reader.iter_messages(topics=[topic], log_time_order=False)]


# ---------------------------------------------------------------------------------------
# MCAP
# ---------------------------------------------------------------------------------------


def test_mcap_counts_schemas_attachments_metadata(run_dir, records):
    path = run_dir / "run.mcap"
    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        topics = {c.id: c.topic for c in summary.channels.values()}
        counts = {topics[cid]: n for cid, n in summary.statistics.channel_message_counts.items()}
        schema_of = {c.topic: summary.schemas[c.schema_id] for c in summary.channels.values()}
        attachments = {a.name: a for a in reader.iter_attachments()}
        metadata = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
    assert counts == {"/tf": N_STEPS, "/scene": 1, **{t: N_STEPS for t in JSON_TOPICS}}
    assert schema_of["/tf"].name == "foxglove.FrameTransforms" and schema_of["/tf"].encoding == "protobuf"
    assert schema_of["/scene"].name == "foxglove.SceneUpdate" and schema_of["/scene"].encoding == "protobuf"
    for t in JSON_TOPICS:
        assert schema_of[t].encoding == "jsonschema"
        js = json.loads(schema_of[t].data)
        assert js["type"] == "object" and "step" in js["properties"]
    assert set(attachments) == {"space_robot.xml", "scenario.toml", "summary.json"}
    ctx = make_context(run_dir)
    assert attachments["space_robot.xml"].data.decode() == ctx.mjcf_xml
    assert attachments["scenario.toml"].data.decode() == ctx.scenario_toml
    summ = json.loads(attachments["summary.json"].data)  # strict JSON: the NaN became null
    assert summ["metrics"]["mw_min"] == 0.125 and summ["nan_value"] is None
    assert metadata == {"mjspace": ctx.metadata}
    assert summary.statistics.message_end_time == int(round(records[-1].time * 1e9))


def test_mcap_json_round_trip_exact(run_dir, records):
    path = run_dir / "run.mcap"
    state = _json_messages(path, "/mjspace/state")
    assert [d["step"] for _m, d in state] == list(range(N_STEPS))
    for (m, d), rec in zip(state, records):
        assert m.log_time == int(round(rec.time * 1e9)) and m.sequence == rec.step + 1  # the SDK counts from 1
        assert d["nonfinite"] == []
        assert d["qpos"] == rec.qpos.tolist()  # exact: repr floats round-trip
        assert d["qvel"] == rec.qvel.tolist()
        assert d["base_quat"] == rec.base_quat.tolist() and d["target_twist"] == rec.target_twist.tolist()
        assert d["theta"] == rec.theta.tolist() and d["thetadot"] == rec.thetadot.tolist()
    cmd = _json_messages(path, "/mjspace/command")
    for (_m, d), rec in zip(cmd, records):
        assert d["command"] == rec.command.tolist()
        assert d["solver_iterations"] == rec.solver_iterations and d["relaxed"] is False
        assert d["controller"] == "qp" and d["solver_status"] == "solved"
    met = _json_messages(path, "/mjspace/metrics")
    for (_m, d), rec in zip(met, records):
        assert d["mw"] == rec.mw and d["track_err_rot"] == rec.track_err_rot
        assert d["extra"] == {"sigma_min": 0.1}
        assert d["nonfinite"] == []
    mom = _json_messages(path, "/mjspace/momentum")
    for (_m, d), rec in zip(mom, records):
        assert d["momentum_plant"] == rec.momentum_plant.tolist()
        assert d["base_twist_pred"] == rec.base_twist_pred.tolist()


def test_mcap_protobuf_tf_and_scene(run_dir, records):
    m = model()
    names = body_names(m)
    sites = site_frames(m)
    msgs = _decoded(run_dir / "run.mcap")
    tf = [(msg, dec) for sname, topic, msg, dec in msgs if topic == "/tf"]
    scene = [(msg, dec) for sname, topic, msg, dec in msgs if topic == "/scene"]
    assert len(tf) == N_STEPS and len(scene) == 1
    parent = [int(x) for x in m.body_parentid]
    for (msg, dec), rec in zip(tf, records):
        assert len(dec.transforms) == (m.nbody - 1) + len(sites)
        assert msg.log_time == int(round(rec.time * 1e9))
        # the kinematic tree: compose each frame's pose up to world and compare with MuJoCo's xpos/xquat
        by_child = {t.child_frame_id: t for t in dec.transforms}
        for i in range(1, m.nbody):
            t = by_child[names[i]]
            assert t.parent_frame_id == ("world" if parent[i] == 0 else names[parent[i]])
            assert t.timestamp.seconds * 10**9 + t.timestamp.nanos == msg.log_time
            p, R = np.zeros(3), np.eye(3)
            f, depth = names[i], 0
            while f != "world":  # world pose = parent world pose * local pose
                tt = by_child[f]
                q = [tt.rotation.w, tt.rotation.x, tt.rotation.y, tt.rotation.z]
                Rl = quat_to_mat(np.array(q))
                p, R = Rl @ p + [tt.translation.x, tt.translation.y, tt.translation.z], Rl @ R
                f, depth = tt.parent_frame_id, depth + 1
            # error budget, per level of the chain: the recorder's 4-term quaternion product (4 eps), its
            # rotation matrix here (6 eps: 2-term quadratic forms), the 3-term matrix product (3 eps);
            # plus the reference's own quat_to_mat (6 eps): 13 eps per level + 6 (positions times |x| [m])
            budget = (13 * depth + 6) * np.finfo(float).eps
            assert np.max(np.abs(p - rec.body_pos[i])) < budget * max(1.0, np.linalg.norm(rec.body_pos[i]))
            assert np.max(np.abs(R - quat_to_mat(rec.body_quat[i]))) < budget
        assert by_child["base"].parent_frame_id == "world" and by_child["target"].parent_frame_id == "world"
        site_tf = {t.child_frame_id: t for t in dec.transforms[m.nbody - 1 :]}
        assert set(site_tf) == {"left/ee", "right/ee", "target/grasp_left", "target/grasp_right"}
        assert site_tf["target/grasp_left"].parent_frame_id == "target"
    smsg, upd = scene[0]
    assert smsg.log_time == 0
    shapes = model_shapes(m)
    kinds = Counter(s.kind for s in shapes)
    ents = {e.id: e for e in upd.entities}
    assert set(ents) == {names[b] for b in {s.body_id for s in shapes}}
    assert all(e.frame_id == e.id and e.frame_locked for e in upd.entities)
    assert sum(len(e.cubes) for e in upd.entities) == kinds["box"]
    assert sum(len(e.cylinders) for e in upd.entities) == kinds["cylinder"] + kinds["capsule"]
    assert sum(len(e.spheres) for e in upd.entities) == 2 * kinds["capsule"]
    assert all(c.top_scale == 1.0 and c.bottom_scale == 1.0 for e in upd.entities for c in e.cylinders)
    # the target's box: half sizes 0.5 0.4 0.3 from the model, not hard-coded here
    cube = ents["target"].cubes[0]
    tgt = [s for s in shapes if names[s.body_id] == "target"][0]
    assert [cube.size.x, cube.size.y, cube.size.z] == pytest.approx(2 * tgt.size)


def test_mcap_non_finite_values_left_out_and_named(tmp_path, records):
    rec = records[3]
    bad = type(rec)(**{**rec.__dict__, "qpos": rec.qpos.copy(), "track_err_rot": float("nan"),
                       "extra": {"sigma_min": float("inf")}})
    bad.qpos[7] = np.inf
    r = McapRecorder()
    r.open(make_context(tmp_path))
    try:
        r.record(records[2])  # the schemas follow the first record
        r.record(bad)
    finally:
        r.close(None)
    (_m, ok_state), (m, state) = _json_messages(tmp_path / "run.mcap", "/mjspace/state")
    (_m2, _ok), (m2, met) = _json_messages(tmp_path / "run.mcap", "/mjspace/metrics")
    assert b"Infinity" not in m.data and b"NaN" not in m2.data and b"null" not in m.data + m2.data
    assert "qpos" not in state and state["nonfinite"] == ["qpos"] and state["qvel"] == rec.qvel.tolist()
    assert "track_err_rot" not in met and met["extra"] == {}
    assert set(met["nonfinite"]) == {"track_err_rot", "extra.sigma_min"}
    assert ok_state["nonfinite"] == [] and ok_state["qpos"] == records[2].qpos.tolist()
    # validate's reader gets NaN back for what was left out, at the field's length
    log = read_mcap(tmp_path / "run.mcap").arrays()
    assert log["qpos"].shape == (2, rec.qpos.size) and np.isnan(log["qpos"][1]).all()
    assert np.array_equal(log["qpos"][0], records[2].qpos) and np.array_equal(log["qvel"][1], rec.qvel)


def test_rerun_mcap_importer_reads_tf(run_dir, tmp_path):
    """Rerun's own MCAP importer (headless, no viewer) turns Protobuf /tf into Transform3D rows."""
    rrd = tmp_path / "imported.rrd"
    rec = rr.RecordingStream("mjspace-import-test", recording_id="import-test")
    rec.save(rrd)
    rec.log_file_from_path(run_dir / "run.mcap")
    rec.flush()
    rec.disconnect()
    store = RrdReader(rrd).stream().collect()
    m = model()
    n_frames = (m.nbody - 1) + len(site_frames(m))
    rows = sum(c.num_rows for c in store.stream() if c.entity_path == "/tf" and not c.is_static)
    assert rows == N_STEPS * n_frames
    cols = [line for line in store.summary().splitlines() if line.startswith("/tf ") and "static=False" in line]
    assert cols and all("Transform3D:translation" in line and "Transform3D:child_frame" in line for line in cols)


# ---------------------------------------------------------------------------------------
# Rerun
# ---------------------------------------------------------------------------------------


def _rows(store) -> dict[tuple[str, bool], int]:
    out: Counter = Counter()
    for c in store.stream():
        out[(c.entity_path, c.is_static)] += c.num_rows
    return out


def test_rerun_entities_and_rows(run_dir):
    reader = RrdReader(run_dir / "run.rrd")
    (entry,) = reader.recordings()
    assert entry.application_id == "mjspace" and entry.recording_id == "test-run"
    assert len(reader.blueprints()) == 1
    store = reader.stream().collect()
    rows = _rows(store)
    m = model()
    names = body_names(m)
    shapes = model_shapes(m)
    for b in {s.body_id for s in shapes}:
        assert rows[("/" + body_entity(names[b]), False)] == N_STEPS
    for s in shapes:
        assert rows[(f"/{body_entity(names[s.body_id])}/geom_{s.geom_id}", True)] == 1
    for j in make_context(run_dir).joint_names:
        assert rows[("/" + joint_entity(j), False)] == N_STEPS
        assert rows[("/" + joint_entity(j), True)] == 1  # SeriesLines
    for p in ("plots/manipulability/mw", "plots/manipulability/ms", "plots/tracking/position",
              "plots/tracking/rotation", "plots/weld/position", "plots/weld/rotation",
              "plots/momentum/linear", "plots/momentum/angular", ELLIPSOID_ENTITY,
              "plots/limits/base_rotation", "plots/limits/clearance_min", "plots/limits/joint_range_margin"):
        assert rows[("/" + p, False)] == N_STEPS, p
    assert rows[("/world/target_path/desired", True)] == 1
    assert rows[("/world/target_path/actual/0000", False)] == math.ceil(N_STEPS / 25)  # one trail segment
    assert rows[("/docs/summary", True)] == 1 and rows[("/docs/manipulability", True)] == 1
    timelines = {t for c in store.stream() for t in c.timeline_names}
    assert timelines == {"sim_time", "step"}  # no wall-clock log_time
    assert "RecordingInfo:start_time" not in store.summary()


def test_rerun_values(run_dir, records):
    """Transforms carry xpos and xquat (converted to xyzw), joint rates their limits."""
    store = RrdReader(run_dir / "run.rrd").stream().collect()
    name = body_names(model())[1]
    tr, quat, steps = [], [], []
    for c in store.stream():
        if c.entity_path == "/" + body_entity(name) and not c.is_static:
            rb = c.to_record_batch()
            tr += rb.column("Transform3D:translation").to_pylist()
            quat += rb.column("Transform3D:quaternion").to_pylist()
            steps += rb.column("step").to_pylist()
    order = np.argsort(steps)
    tr = np.array([t[0] for t in tr])[order]
    quat = np.array([q[0] for q in quat])[order]
    want_p = np.array([r.body_pos[1] for r in records])
    want_q = np.array([r.body_quat[1] for r in records])[:, [1, 2, 3, 0]]
    np.testing.assert_allclose(tr, want_p, atol=1e-6)  # float32 in Rerun
    np.testing.assert_allclose(quat, want_q, atol=1e-6)
    jn = make_context(run_dir).joint_names[0]
    vals = []
    for c in store.stream():
        if c.entity_path == "/" + joint_entity(jn) and not c.is_static:
            vals += c.to_record_batch().column("Scalars:scalars").to_pylist()
    vals = np.array(vals)
    assert vals.shape == (N_STEPS, 2)  # rate and command; the limit is drawn once per group
    np.testing.assert_array_equal(np.sort(vals[:, 0]), np.sort([r.thetadot[0] for r in records]))
    lims = []
    for c in store.stream():
        if c.entity_path == "/" + limit_entity("left") and not c.is_static:
            lims += c.to_record_batch().column("Scalars:scalars").to_pylist()
    np.testing.assert_array_equal(np.array(lims), np.tile([0.5, -0.5], (N_STEPS, 1)))
    groups = {c.entity_path for c in store.stream() if c.entity_path.endswith("/limit")}
    assert groups == {"/" + limit_entity("left"), "/" + limit_entity("right")}


def test_rerun_limit_plots(run_dir, records):
    """Issue 15's figures (base rotation, closest pair, joint-range margin) read back by Rerun's own
    reader equal the records' values per step (float64 scalars: exact), each plot in the blueprint."""
    reader = RrdReader(run_dir / "run.rrd")
    store = reader.stream().collect()
    for entity, field in (
        ("/plots/limits/base_rotation", "base_rotation"),
        ("/plots/limits/clearance_min", "clearance_min"),
        ("/plots/limits/joint_range_margin", "joint_range_margin"),
    ):
        vals, steps = [], []
        for c in store.stream():
            if c.entity_path == entity and not c.is_static:
                rb = c.to_record_batch()
                vals += rb.column("Scalars:scalars").to_pylist()
                steps += rb.column("step").to_pylist()
        got = np.array(vals)[np.argsort(steps), 0]
        want = np.array([getattr(r, field) for r in records])
        assert np.ptp(want) > 0, field  # the records vary: a constant column would not show a mix-up
        np.testing.assert_array_equal(got, want, err_msg=field)
    (bp,) = reader.blueprints()
    origins = set()
    for c in reader.stream(store=bp).collect().stream():
        rb = c.to_record_batch()
        if "ViewBlueprint:space_origin" in rb.column_names:
            origins.update(o[0] for o in rb.column("ViewBlueprint:space_origin").to_pylist())
    assert {"plots/limits/base_rotation", "plots/limits/clearance_min", "plots/limits/joint_range_margin"} <= origins


def test_fast_columns_equal_archetype_columns():
    rng = np.random.default_rng(1)
    fc = FastColumns()
    T, Q = rng.normal(size=(7, 3)), rng.normal(size=(7, 4))
    S = rng.normal(size=(7, 4))
    cases = [
        (rr.Transform3D, "translation", T, rr.Transform3D.columns(translation=T)),
        (rr.Transform3D, "quaternion", Q, rr.Transform3D.columns(quaternion=Q)),
        (rr.Ellipsoids3D, "half_sizes", T, rr.Ellipsoids3D.columns(half_sizes=T)),
        (rr.Ellipsoids3D, "quaternions", Q, rr.Ellipsoids3D.columns(quaternions=Q)),
        (rr.Scalars, "scalars", S, rr.Scalars.columns(scalars=S).partition([4] * 7)),
    ]
    for arch, field, data, ref in cases:
        fast = fc.column(arch, field, data)
        (slow,) = list(ref)
        assert fast.component_descriptor() == slow.component_descriptor()
        assert fast.as_arrow_array().equals(slow.as_arrow_array()), (arch.__name__, field)


def test_linear_velocity_ellipsoid():
    rng = np.random.default_rng(2)
    A = rng.normal(size=(5, 14, 6))
    M = np.swapaxes(A, -1, -2) @ A
    half, R = linear_velocity_ellipsoid(M)
    for k in range(5):
        # the shadow of the 6-D ellipsoid: S^-1 is the vv block of M^-1
        S_inv = np.linalg.inv(M[k])[:3, :3]
        np.testing.assert_allclose(R[k] @ np.diag(half[k] ** 2) @ R[k].T, S_inv, rtol=1e-9, atol=1e-12)
        assert np.linalg.det(R[k]) == pytest.approx(1.0)
        # each axis end v maximises over w: min_w [v; w]^T M [v; w] == 1
        for i in range(3):
            v = half[k, i] * R[k][:, i]
            w = -np.linalg.solve(M[k][3:, 3:], M[k][3:, :3] @ v)
            x = np.concatenate([v, w])
            assert x @ M[k] @ x == pytest.approx(1.0)
    # the drawing scale of the ellipsoid: the largest 1-2-5 value not above the ideal one
    assert [nice_scale(x) for x in (1.96, 5.89, 0.031, 10.0, 0.5)] == pytest.approx([1, 5, 0.02, 10, 0.5])
    # singular M_ww: no exception, finite half sizes where S is positive
    Ms = np.diag([1.0, 2.0, 4.0, 0.0, 0.0, 0.0])
    h, _ = linear_velocity_ellipsoid(Ms)
    np.testing.assert_allclose(np.sort(h), [0.5, 1 / math.sqrt(2), 1.0])


def test_rerun_ellipsoid_rows_scaled(tmp_path, records):
    r = RerunRecorder(ellipsoid_scale=2.0, batch_steps=8)
    r.open(make_context(tmp_path, reference=False))
    try:
        for rec in records[:10]:
            r.record(rec)
    finally:
        r.close(None)
    store = RrdReader(tmp_path / "run.rrd").stream().collect()
    half = []
    for c in store.stream():
        if c.entity_path == "/" + ELLIPSOID_ENTITY and not c.is_static:
            half += [h[0] for h in c.to_record_batch().column("Ellipsoids3D:half_sizes").to_pylist()]
    want, _ = linear_velocity_ellipsoid(np.array([rec.manip_matrix for rec in records[:10]]))
    np.testing.assert_allclose(np.sort(np.array(half), axis=1), np.sort(2.0 * want, axis=1), rtol=1e-6)
    rows = _rows(store)
    assert ("/world/target_path/desired", True) not in rows
    assert rows[("/docs/manipulability", True)] == 1 and rows[("/" + ELLIPSOID_ENTITY, True)] == 1
    assert r.scale_used == 2.0


# ---------------------------------------------------------------------------------------
# A writer killed before close()
# ---------------------------------------------------------------------------------------


class _Pipe(io.RawIOBase):
    """A file read as a non-seekable stream, the way a pipe would deliver it."""

    def __init__(self, f):
        self._f = f

    def readable(self):
        return True

    def seekable(self):
        return False

    def readinto(self, b):
        return self._f.readinto(b)


@pytest.mark.filterwarnings("ignore:RRD file has no footer")  # read while the writer still has it open
@pytest.mark.parametrize("flush_seconds, sent", [(1e-9, 200), (3600.0, 0)])
def test_rerun_batch_goes_out_on_the_wall_clock(tmp_path, flush_seconds, sent):
    """A batch far longer than the run still reaches the file once flush_seconds of wall time have
    passed, at the next look at the clock (every 100 steps): 250 steps give 200 rows; with an hour
    to wait, none before close."""
    r = RerunRecorder(batch_steps=10**6, flush_seconds=flush_seconds)
    r.open(make_context(tmp_path))
    for rec in make_records(250):
        r.record(rec)
    name = body_names(model())[1]
    # What the recorder handed the SDK, written out before the file is read while open: without this the
    # SDK's writer thread can be mid-frame (seen once in CI: "payload exceeds file size"). The recorder's
    # own batch is not the SDK's to flush, so this cannot make rows appear that the recorder held back.
    r._rec.flush()
    rows = _rows(RrdReader(tmp_path / "run.rrd").stream().collect())
    assert rows.get((f"/{body_entity(name)}", False), 0) == sent
    r.close(None)
    rows = _rows(RrdReader(tmp_path / "run.rrd").stream().collect())
    assert rows[(f"/{body_entity(name)}", False)] == 250


@pytest.mark.filterwarnings("ignore:RRD file has no footer")  # expected: the writer never closed it
def test_killed_writer_leaves_readable_files(tmp_path):
    n, every = 35, 10
    code = f"""
import os, signal, sys
sys.path.insert(0, {str(Path(__file__).resolve().parent)!r})
from _records import make_records, make_context
from mjspace.recorders import McapRecorder, RerunRecorder
recs = make_records({n})
rs = [McapRecorder(flush_every={every}), RerunRecorder(batch_steps={every})]
ctx = make_context({str(tmp_path)!r})
for r in rs:
    r.open(ctx)
for rec in recs:
    for r in rs:
        r.record(rec)
os.kill(os.getpid(), signal.SIGKILL)
"""
    proc = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, timeout=120)
    assert proc.returncode == -signal.SIGKILL, proc.stderr.decode()[-2000:]

    path = tmp_path / "run.mcap"
    with open(path, "rb") as f:  # the seeking reader needs the summary section, which is missing
        with pytest.raises((McapError, ValueError, EOFError)):
            list(make_reader(f).iter_messages())
    counts: Counter = Counter()
    steps = []
    with open(path, "rb") as f:
        reader = make_reader(_Pipe(f), decoder_factories=[mcap_protobuf.decoder.DecoderFactory()])
        assert type(reader).__name__ == "NonSeekingReader"
        try:
            for _s, channel, message in reader.iter_messages(log_time_order=False):
                counts[channel.topic] += 1
                if channel.topic == "/mjspace/state":
                    steps.append(json.loads(message.data)["step"])
        except McapError:  # the stream ends inside the unfinished chunk
            pass
    assert counts["/scene"] == 1
    assert 0 < counts["/mjspace/state"] <= n
    assert counts["/mjspace/state"] >= (n // every) * every  # every flushed chunk survived
    assert steps == list(range(len(steps)))
    assert len({counts[t] for t in ("/tf",) + JSON_TOPICS}) == 1

    store = RrdReader(tmp_path / "run.rrd").stream().collect()
    rows = _rows(store)
    name = body_names(model())[1]
    got = rows[("/" + body_entity(name), False)]
    assert (n // every) * every <= got <= n
    for shape in model_shapes(model()):  # the static robot was written at open
        assert rows[(f"/{body_entity(body_names(model())[shape.body_id])}/geom_{shape.geom_id}", True)] == 1

    report = inspect(tmp_path)
    assert "INCOMPLETE" in report and "/mjspace/state" in report


# ---------------------------------------------------------------------------------------
# mjspace inspect
# ---------------------------------------------------------------------------------------


def test_inspect_report(run_dir, records):
    text = inspect(run_dir)
    mcap_only = inspect(run_dir / "run.mcap")
    assert text.startswith(mcap_only.split("summary (")[0])  # the folder adds the .rrd after the MCAP
    for topic in ("/tf", "/scene") + JSON_TOPICS:
        assert topic in text
    assert "foxglove.FrameTransforms" in text and "foxglove.SceneUpdate" in text
    line = [ln for ln in text.splitlines() if ln.strip().startswith("/mjspace/state")][0]
    assert line.split()[-1] == str(N_STEPS)
    assert f"duration {records[-1].time:.3f} s" in text
    assert "space_robot.xml" in text and "scenario.toml" in text
    assert "INCOMPLETE" not in text
    # the .rrd: entities with their row counts, timelines with their ranges
    rep = inspect_report(run_dir)
    rrd = rep["rrd"]
    rows = {e["path"]: e for e in rrd["entities"]}
    name = body_names(model())[1]
    assert rows["/" + body_entity(name)]["rows"] == N_STEPS and rows["/docs/run"]["static_rows"] == 1
    assert rrd["timelines"]["step"] == {"kind": "sequence", "min": 0, "max": N_STEPS - 1}
    assert rrd["timelines"]["sim_time"]["max"] == pytest.approx(records[-1].time, abs=1e-9)
    assert rrd["recordings"] == [{"application_id": "mjspace", "recording_id": "test-run"}]
    assert f"/{body_entity(name)}" in text and "timeline step (sequence): 0 .. 59" in text
    # the whole summary, grouped: nothing cut
    assert rep["summary"] == {"outcome": {"ended": "completed"}, "run": {"mw_min": 0.125}}
    assert text.endswith("summary (" + str(run_dir / "summary.json") + "):\n  outcome:\n    ended: completed\n"
                         "  run:\n    mw_min: 0.125")
    json.dumps(rep)  # JSON-ready as it is


def test_inspect_whole_summary_grouped():
    from mjspace.recorders.inspect import SUMMARY_GROUPS, _flat, _grouped

    summary = {"ended": "completed", "valid": True, "tracking": {"position_m": {"max": 1e-3}},
               "momentum": {"max_abs_P": 1e-12}, "validation": {"checks": [{"name": "P", "passed": True}] * 80},
               "timing": {"wall_time_s": 1.0}, "new_key": 3}
    g = _grouped(summary)
    assert list(g) == ["outcome", "tracking", "momentum", "validation", "run"]
    assert g["run"] == {"timing": {"wall_time_s": 1.0}, "new_key": 3}
    flat = dict(_flat(g["validation"]))
    assert len(flat) == 2 * 80 and flat["validation.checks[79].name"] == "P"
    assert set(SUMMARY_GROUPS) == {"outcome", "tracking", "momentum", "validation", "run"}


def test_inspect_errors(tmp_path):
    with pytest.raises(MjspaceError, match="no such run folder"):
        inspect(tmp_path / "nope")
    with pytest.raises(MjspaceError, match="no run.mcap or run.rrd"):
        inspect(tmp_path)
    (tmp_path / "x.rrd").write_bytes(b"not a rerun file")
    with pytest.raises(MjspaceError, match="not a readable Rerun file"):
        inspect(tmp_path / "x.rrd")
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(b"this is not an mcap file")
    with pytest.raises(MjspaceError, match="not an MCAP file"):
        inspect(bad)


def test_recorder_misuse(tmp_path, records):
    with pytest.raises(MjspaceError):
        McapRecorder(flush_every=0)
    with pytest.raises(MjspaceError):
        RerunRecorder(batch_steps=0)
    with pytest.raises(MjspaceError):
        RerunRecorder(ellipsoid_scale=-1.0)
    for bad in (0.0, -1.0, float("nan")):
        with pytest.raises(MjspaceError, match="flush_seconds"):
            RerunRecorder(flush_seconds=bad)
    # the batch: long for a file (the SDK's memory grows per chunk), short when a viewer watches
    assert RerunRecorder().batch_steps == 3000 and RerunRecorder(connect="127.0.0.1:9876").batch_steps == 100
    r = McapRecorder()
    with pytest.raises(MjspaceError, match="before open"):
        r.record(records[0])
    r.close(None)  # closing a recorder that never opened is harmless
    r.open(make_context(tmp_path))
    r.close(None)
    r.close(None)  # and closing twice
    with pytest.raises(MjspaceError, match="after close"):
        r.record(records[0])
    blocked = tmp_path / "file"
    blocked.write_text("x")
    with pytest.raises(MjspaceError, match="cannot create"):
        McapRecorder().open(make_context(blocked / "sub"))
    if os.name == "posix":
        with pytest.raises(MjspaceError, match="cannot create"):
            RerunRecorder().open(make_context(blocked / "sub"))


# ---------------------------------------------------------------------------------------
# Geometry from any model; determinism
# ---------------------------------------------------------------------------------------

OTHER_XML = """
<mujoco>
  <asset><mesh name="tet" vertex="0 0 0  0.2 0 0  0 0.2 0  0 0 0.2"/></asset>
  <worldbody>
    <geom type="plane" size="1 1 0.1"/>
    <body name="thing" pos="0 0 1">
      <freejoint/>
      <geom type="mesh" mesh="tet"/>
      <geom type="sphere" size="0.1" pos="0.3 0 0"/>
      <geom type="ellipsoid" size="0.1 0.2 0.3"/>
      <geom type="box" size="0.1 0.1 0.1" group="3"/>
      <geom type="sphere" size="0.05" rgba="1 0 0 0"/>
      <body name="thing/arm" pos="0.5 0 0">
        <joint name="hinge" type="hinge"/>
        <geom type="capsule" fromto="0 0 0 0.4 0 0" size="0.03" rgba="0 1 0 1"/>
      </body>
    </body>
  </worldbody>
</mujoco>
"""


def _blank_records(m, n):
    import mujoco

    from mjspace.recorders.record import StepRecord

    d = mujoco.MjData(m)
    out = []
    for k in range(n):
        d.qvel[:] = 0.1
        mujoco.mj_step(m, d, 10)
        mujoco.mj_forward(m, d)
        z3, z6 = np.zeros(3), np.zeros(6)
        q = np.array([1.0, 0, 0, 0])
        out.append(StepRecord(
            step=k, time=float(d.time), qpos=d.qpos.copy(), qvel=d.qvel.copy(), body_pos=d.xpos.copy(),
            body_quat=d.xquat.copy(), base_pos=d.xpos[1].copy(), base_quat=d.xquat[1].copy(), base_twist=z6,
            theta=d.qpos[7:].copy(), thetadot=d.qvel[6:].copy(), target_pos=d.xpos[2].copy(), target_quat=q,
            target_twist=z6, target_pos_des=z3, target_quat_des=q, target_twist_des=z6, command=np.zeros(1),
            controller="none", solver_status="end", solver_iterations=0, equality_miss=0.0, relaxed=False,
            damping=0.0, control_time=0.0, mw=1.0, ms=1.0, manip_matrix=np.eye(6), track_err_pos=0.0,
            track_err_rot=float("nan"), weld_err_pos=0.0, weld_err_rot=0.0, momentum_plant=z6,
            momentum_model=z6, base_twist_pred=z6,
        ))
    return out


def test_geometry_of_another_model(tmp_path):
    """Meshes, spheres, ellipsoids; planes, hidden groups and invisible geoms left out; '/' in names."""
    import mujoco

    from mjspace.recorders.record import RunContext

    m = mujoco.MjModel.from_xml_string(OTHER_XML)
    shapes = model_shapes(m)
    assert [s.kind for s in shapes] == ["mesh", "sphere", "ellipsoid", "capsule"]
    assert shapes[0].vertices.shape[1] == 3 and shapes[0].faces.shape[1] == 3
    ctx = RunContext(out_dir=tmp_path, model=m, mjcf_xml=OTHER_XML, scenario_toml="", metadata={"run_name": "other"},
                     joint_names=["hinge"], rate_limit=np.array([1.0]))
    recs = [McapRecorder(), RerunRecorder(batch_steps=4)]
    for r in recs:
        r.open(ctx)
    try:
        for rec in _blank_records(m, 6):
            for r in recs:
                r.record(rec)
    finally:
        for r in recs:
            r.close(None)
    ((_s, _t, _m, upd),) = [x for x in _decoded(tmp_path / "run.mcap") if x[1] == "/scene"]
    ents = {e.id: e for e in upd.entities}
    assert set(ents) == {"thing", "thing/arm"}
    assert len(ents["thing"].triangles) == 1 and len(ents["thing"].spheres) == 2
    assert len(ents["thing"].triangles[0].indices) == 3 * len(shapes[0].faces)
    assert len(ents["thing/arm"].cylinders) == 1 and len(ents["thing/arm"].spheres) == 2
    rows = _rows(RrdReader(tmp_path / "run.rrd").stream().collect())
    assert rows[("/world/robot/thing", False)] == 6
    assert rows[("/world/robot/thing\\/arm", False)] == 6  # escaped: not nested under "thing"
    assert rows[(f"/world/robot/thing/geom_{shapes[0].geom_id}", True)] == 1
    # Rerun's capsule starts at one end of MuJoCo's fromto segment and points to the other
    store = RrdReader(tmp_path / "run.rrd").stream().collect()
    (chunk,) = [c for c in store.stream() if c.entity_path == f"/world/robot/thing\\/arm/geom_{shapes[3].geom_id}"]
    rb = chunk.to_record_batch()
    start = np.array(rb.column("Capsules3D:translations").to_pylist()[0][0])
    qx, qy, qz, qw = rb.column("Capsules3D:quaternions").to_pylist()[0][0]
    length = rb.column("Capsules3D:lengths").to_pylist()[0][0]
    from mjspace.model.lie import quat_to_mat

    end = start + quat_to_mat(np.array([qw, qx, qy, qz]))[:, 2] * length
    ends = sorted([start.tolist(), end.tolist()])
    np.testing.assert_allclose(ends, [[0, 0, 0], [0.4, 0, 0]], atol=1e-6)


def _content(store) -> dict:
    """Entity -> rows (without Rerun's row ids), sorted: what a viewer would show."""
    out: dict = {}
    for c in store.stream():
        rb = c.to_record_batch()
        cols = [n for n in rb.schema.names if n != "rerun.controls.RowId"]
        rows = list(zip(*[rb.column(n).to_pylist() for n in cols])) if cols else []
        out.setdefault((c.entity_path, c.is_static, tuple(cols)), []).extend(repr(r) for r in rows)
    return {k: sorted(v) for k, v in out.items()}


def test_same_run_same_content(tmp_path, records):
    paths = []
    for name in ("a", "b"):
        out = tmp_path / name
        rs = [McapRecorder(), RerunRecorder(batch_steps=16)]
        ctx = make_context(out, run_name="same-run")
        for r in rs:
            r.open(ctx)
        for rec in records[:20]:
            for r in rs:
                r.record(rec)
        for r in rs:
            r.close({"ended": "completed"})
        paths.append(out)
    a, b = paths
    assert (a / "run.mcap").read_bytes() == (b / "run.mcap").read_bytes()
    ra, rb = RrdReader(a / "run.rrd"), RrdReader(b / "run.rrd")
    assert ra.recordings()[0].recording_id == rb.recordings()[0].recording_id == "same-run"
    assert _content(ra.stream().collect()) == _content(rb.stream().collect())


def test_tf_encoder_matches_protobuf():
    """The hand-written wire format decodes, with the schema's own classes, to the same message."""
    from foxglove_schemas_protobuf.FrameTransforms_pb2 import FrameTransforms

    from mjspace.recorders.tf_encoder import TfEncoder

    rng = np.random.default_rng(3)
    frames = [("world", "base"), ("world", "left/link1"), ("base", "ünïcode/ee"), ("world", "x" * 200)]
    enc = TfEncoder(frames)
    pos, quat = rng.normal(size=(4, 3)), rng.normal(size=(4, 4))
    pos[0] = 0.0  # explicit zeros are fine on the wire
    enc.set(slice(0, 4), pos, quat)
    for ns in (0, 999, 10**9, 12_345_678_901):
        ref = FrameTransforms()
        for (par, ch), p, q in zip(frames, pos, quat):
            t = ref.transforms.add()
            t.timestamp.FromNanoseconds(ns)
            t.parent_frame_id, t.child_frame_id = par, ch
            t.translation.x, t.translation.y, t.translation.z = p
            t.rotation.w, t.rotation.x, t.rotation.y, t.rotation.z = q
        assert FrameTransforms.FromString(enc.encode(ns)) == ref
