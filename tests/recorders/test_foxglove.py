"""What Foxglove makes of run.mcap: schemas its parser accepts, messages that match them, the layout
file, and the live WebSocket server (a real client on loopback).

``parse_json_schema`` below encodes the rules of Foxglove's open-source JSON-Schema parser,
``parseJsonSchema`` in ``packages/mcap-support/src/parseJsonSchema.ts`` of
github.com/lichtblick-suite/lichtblick (commit 3845f41691c1ba03e1c01f60a5c71182e065d118; the same
file in github.com/foxglove/studio at 9abf66535509a1bc62df53a3508e627415a620e3). It raises
where that code throws, with the same messages, and returns the field types it would derive.
"""

from __future__ import annotations

import asyncio
import json
import re
import struct
import sys
from pathlib import Path

import jsonschema
import numpy as np
import pytest
from mcap.reader import make_reader

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _records import make_context, make_records  # noqa: E402

from mjspace.recorders import LiveServer, McapRecorder  # noqa: E402
from mjspace.recorders.channels import TOPIC_FIELDS  # noqa: E402
from mjspace.recorders.run_folder import LAYOUT  # noqa: E402

JSON_TOPICS = tuple(TOPIC_FIELDS)
N_STEPS = 30


def parse_json_schema(schema: dict, type_name: str, key_path: tuple[str, ...] = ()) -> dict[str, list[dict]]:
    """Datatypes {type name: fields} as parseJsonSchema derives them; ValueError where it throws."""
    datatypes: dict[str, list[dict]] = {}

    def add(s: dict, name: str, path: tuple[str, ...]) -> None:
        if s.get("type") != "object":
            raise ValueError(f'Expected "type": "object" for schema {name}, got {json.dumps(s.get("type"))}')
        props = s.get("properties")
        if not isinstance(props, dict):  # Object.entries(undefined) throws a TypeError
            raise ValueError(f"schema {name} has no properties")
        fields = []
        for fname, fs in props.items():
            where = ".".join(path + (fname,))
            if isinstance(fs.get("oneOf"), list):
                if all(isinstance(alt.get("const"), (int, float)) for alt in fs["oneOf"]):
                    fields.append({"name": fname, "type": "uint32"})
                    continue
                raise ValueError(f"Unsupported type for {where}: oneOf alternatives must have number values")
            t = fs.get("type")
            if t == "boolean":
                fields.append({"name": fname, "type": "bool"})
            elif t == "string":
                enc = fs.get("contentEncoding")
                if enc is None:
                    fields.append({"name": fname, "type": "string"})
                elif enc == "base64":
                    fields.append({"name": fname, "type": "uint8", "isArray": True})
                else:
                    raise ValueError(f"Unsupported contentEncoding {json.dumps(enc)} in {where}")
            elif t in ("number", "integer"):
                fields.append({"name": fname, "type": "float64"})
            elif t == "object":
                add(fs, f"{name}.{fname}", path + (fname,))
                fields.append({"name": fname, "type": f"{name}.{fname}", "isComplex": True})
            elif t == "array":
                items = fs.get("items")
                it = items.get("type") if isinstance(items, dict) else None
                if it == "boolean":
                    fields.append({"name": fname, "type": "bool", "isArray": True})
                elif it == "string":
                    if items.get("contentEncoding") is not None:
                        raise ValueError(f"Unsupported contentEncoding for array item {where}")
                    fields.append({"name": fname, "type": "string", "isArray": True})
                elif it in ("number", "integer"):
                    fields.append({"name": fname, "type": "float64", "isArray": True})
                elif it == "object":
                    add(items, f"{name}.{fname}", path + (fname,))
                    fields.append({"name": fname, "type": f"{name}.{fname}", "isComplex": True, "isArray": True})
                else:
                    raise ValueError(f"Unsupported type {json.dumps(it)} for array item {where}")
            else:  # "null", a list of type names, or no type
                raise ValueError(f"Unsupported type {json.dumps(t)} for {where}")
        datatypes[name] = fields

    add(schema, type_name, key_path)
    return datatypes


@pytest.fixture(scope="module")
def records():
    recs = make_records(N_STEPS)
    recs[5].track_err_rot = float("nan")  # a free attitude: NaN in the record
    recs[6].extra = {**recs[6].extra, "sigma_min": float("inf")}
    return recs


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory, records):
    out = tmp_path_factory.mktemp("fox")
    r = McapRecorder(flush_every=10)
    r.open(make_context(out))
    try:
        for rec in records:
            r.record(rec)
    finally:
        r.close({"ended": "completed"})
    return out


def _schemas_and_messages(path: Path):
    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        schemas = {c.topic: summary.schemas[c.schema_id] for c in summary.channels.values()}
        msgs: dict[str, list[dict]] = {}
        for _s, ch, m in reader.iter_messages(topics=list(JSON_TOPICS)):
            msgs.setdefault(ch.topic, []).append(json.loads(m.data))
    return schemas, msgs


def test_parser_rejects_what_foxglove_rejected():
    """The encoded rules fail on the schemas the logs had before (so the check below can fail)."""
    old = {"type": "object", "properties": {"time": {"type": ["number", "null"]}}}
    with pytest.raises(ValueError, match=re.escape('Unsupported type ["number", "null"] for time')):
        parse_json_schema(old, "mjspace.State")
    with pytest.raises(ValueError, match="no properties"):
        parse_json_schema({"type": "object", "properties": {"extra": {"type": "object"}}}, "m")
    with pytest.raises(ValueError, match="array item m"):
        parse_json_schema({"type": "object", "properties": {"m": {"type": "array", "items": {"type": "array"}}}}, "x")


def test_every_channel_schema_is_accepted_by_foxglove(run_dir):
    schemas, _ = _schemas_and_messages(run_dir / "run.mcap")
    for topic in JSON_TOPICS:
        s = schemas[topic]
        assert s.encoding == "jsonschema"
        types = parse_json_schema(json.loads(s.data), s.name)
        top = {f["name"]: f for f in types[s.name]}
        assert top["time"]["type"] == "float64" and top["nonfinite"] == {"name": "nonfinite", "type": "string",
                                                                            "isArray": True}
    fields = {f["name"] for f in parse_json_schema(json.loads(schemas["/mjspace/state"].data), "s")["s"]}
    assert {"time", "qpos", "qvel"} <= fields  # what `validate` reads


def test_every_message_matches_its_schema(run_dir, records):
    schemas, msgs = _schemas_and_messages(run_dir / "run.mcap")
    for topic in JSON_TOPICS:
        validator = jsonschema.Draft202012Validator(json.loads(schemas[topic].data))
        assert len(msgs[topic]) == N_STEPS
        for m in msgs[topic]:
            validator.validate(m)
    met = msgs["/mjspace/metrics"]
    assert "track_err_rot" not in met[5] and met[5]["nonfinite"] == ["track_err_rot"]
    assert met[6]["nonfinite"] == ["extra.sigma_min"] and "sigma_min" not in met[6]["extra"]
    assert met[4]["track_err_rot"] == records[4].track_err_rot and met[4]["nonfinite"] == []
    cmd = msgs["/mjspace/command"]
    for m, rec in zip(cmd, records):
        assert m["thetadot_max_abs"] == float(np.max(np.abs(rec.thetadot)))
        assert m["rate_limit"] == 0.5


def test_new_record_fields_reach_the_schema(tmp_path, records):
    """A field another part of the code adds to the record is published without touching the recorder."""
    import dataclasses

    from mjspace.recorders.record import StepRecord

    Extended = dataclasses.make_dataclass("Extended", [("joint_margin", np.ndarray, dataclasses.field(default=None))],
                                          bases=(StepRecord,))
    recs = [Extended(**{**r.__dict__, "joint_margin": np.full(14, 0.25 + k)}) for k, r in enumerate(records[:3])]
    from mjspace.recorders import channels

    chans = {c.topic: c for c in channels.json_channels(records[0])}
    assert "joint_margin" not in chans["/mjspace/metrics"].schema["properties"]
    chans = {c.topic: c for c in channels.json_channels(recs[0])}
    s = chans["/mjspace/metrics"].schema
    assert s["properties"]["joint_margin"] == {"type": "array", "items": {"type": "number"}, "minItems": 14,
                                               "maxItems": 14}
    parse_json_schema(s, s["title"])
    assert json.loads(chans["/mjspace/metrics"].encode(recs[2]))["joint_margin"] == [2.25] * 14


def test_layout_file(run_dir):
    layout = json.loads((run_dir / LAYOUT).read_text())
    cfg = layout["configById"]
    three = cfg["3D!robot"]
    assert three["topics"]["/scene"]["visible"] is True and three["followTf"] == "world"
    cam = three["cameraState"]
    assert 3.0 < cam["distance"] < 30.0 and len(cam["targetOffset"]) == 3
    # every panel of the mosaic has a config and every config is placed
    placed = set()

    def walk(node):
        if isinstance(node, str):
            placed.add(node)
        else:
            walk(node["first"])
            walk(node["second"])

    walk(layout["layout"])
    assert placed == set(cfg)
    # every plotted path names a field of its channel's schema (and an index within the array)
    schemas, _ = _schemas_and_messages(run_dir / "run.mcap")
    props = {t: json.loads(schemas[t].data)["properties"] for t in JSON_TOPICS}
    paths = [p["value"] for k, c in cfg.items() if k.startswith("Plot!") for p in c["paths"]]
    assert len(paths) >= 20
    for path in paths:
        topic, field, idx = re.fullmatch(r"(/mjspace/\w+)\.(\w+)(?:\[(\d+)\])?", path).groups()
        f = props[topic][field]
        if idx is None:
            assert f["type"] == "number", path
        else:
            assert f["type"] == "array" and int(idx) < f["maxItems"], path
    titles = {c.get("foxglovePanelTitle") for c in cfg.values()}
    assert {"tracking error", "manipulability", "largest joint rate vs limit [rad/s]"} <= titles


def lichtblick_camera_position(cam: dict) -> np.ndarray:
    """Where Lichtblick puts the perspective camera for a cameraState [m]: ``#updateCameras`` in
    packages/suite-base/src/panels/ThreeDeeRender/renderables/CameraStateSettings.ts
    (lichtblick-suite/lichtblick at 1dd7d74a): three.js ``setFromSpherical(distance, phi,
    -thetaOffset)`` (x = r sin(phi) sin(theta), y = r cos(phi), z = r sin(phi) cos(theta)),
    rotated +90 deg about x (y up -> z up), plus targetOffset."""
    r, phi, theta = cam["distance"], np.radians(cam["phi"]), -np.radians(cam["thetaOffset"])
    x, y, z = r * np.sin(phi) * np.sin(theta), r * np.cos(phi), r * np.sin(phi) * np.cos(theta)
    return np.array([x, -z, y]) + np.asarray(cam["targetOffset"])


def test_layout_camera_looks_from_the_rerun_views_direction(run_dir, records):
    from mjspace.recorders.rerun_blueprint import eye_for

    cam = json.loads((run_dir / LAYOUT).read_text())["configById"]["3D!robot"]["cameraState"]
    eye = lichtblick_camera_position(cam)
    target = np.asarray(cam["targetOffset"])
    points = records[0].body_pos[1:]
    lo, hi = points.min(axis=0), points.max(axis=0)
    assert np.all(target >= lo) and np.all(target <= hi)  # it looks at the system
    rr_eye, rr_look = eye_for(points)
    want = (np.asarray(rr_eye) - rr_look) / np.linalg.norm(np.subtract(rr_eye, rr_look))
    got = (eye - target) / np.linalg.norm(eye - target)
    np.testing.assert_allclose(got, want, atol=1e-12)  # same side as the Rerun view (checked by eye there)
    assert np.linalg.norm(eye - target) > 0.5 * np.linalg.norm(hi - lo)  # far enough to frame it


def test_live_server_serves_the_run(tmp_path, records):
    """A Foxglove WebSocket client on loopback (subprotocol foxglove.sdk.v1, as the SDK 0.30 server
    requires) sees the channels advertised and receives the steps as they are recorded."""
    import websockets

    live = LiveServer(host="127.0.0.1", port=0)
    r = McapRecorder(flush_every=10, live=live)
    r.open(make_context(tmp_path))

    async def client():
        url = f"ws://127.0.0.1:{live.port_bound}"
        async with websockets.connect(url, subprotocols=["foxglove.sdk.v1"], open_timeout=10) as ws:
            topics: dict[str, int] = {}
            while "/mjspace/metrics" not in topics:
                msg = json.loads(await asyncio.wait_for(ws.recv(), 10))
                if msg.get("op") == "advertise":
                    topics.update({c["topic"]: c["id"] for c in msg["channels"]})
            assert topics.keys() >= {"/tf", "/scene", *JSON_TOPICS}
            await ws.send(json.dumps({"op": "subscribe", "subscriptions": [
                {"id": 7, "channelId": topics["/mjspace/metrics"]}]}))
            await asyncio.sleep(0.5)
            got = []
            for rec in records[2:12]:
                r.record(rec)
            while len(got) < 10:
                data = await asyncio.wait_for(ws.recv(), 10)
                if isinstance(data, bytes) and data[0] == 1:  # opcode 1: message data
                    sub, ts = struct.unpack_from("<IQ", data, 1)
                    assert sub == 7
                    got.append((ts, json.loads(data[13:])))
            return got

    try:
        r.record(records[0])  # the JSON channels appear with the first record
        r.record(records[1])
        got = asyncio.run(asyncio.wait_for(client(), 60))
    finally:
        r.close(None)
    assert [m["step"] for _ts, m in got] == [rec.step for rec in records[2:12]]
    assert [ts for ts, _m in got] == [int(round(rec.time * 1e9)) for rec in records[2:12]]
    with open(tmp_path / "run.mcap", "rb") as f:  # the file got every step too
        assert make_reader(f).get_summary().statistics.message_count == 1 + 12 * 5
