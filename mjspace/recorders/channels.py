"""The JSON channels of ``run.mcap``, derived from the step record.

Every field of :class:`mjspace.record.StepRecord` is published on one topic (``TOPIC_FIELDS``
says which; a field it does not name goes to ``/mjspace/metrics``), so a field added to the
record reaches Foxglove without touching this module. Its schema entry is derived from the
field's value at the first step and its description from the field's comment in
``record.py``.

The schemas obey the rules of Foxglove's open-source JSON-Schema parser (``parseJsonSchema``
in Foxglove studio / Lichtblick, ``packages/mcap-support/src/parseJsonSchema.ts``; the test
suite encodes them): one type name per field; arrays of numbers, strings, booleans or
objects, never arrays of arrays; every object lists its properties.

Non-finite numbers: JSON cannot hold NaN or inf, and a ``"null"`` type would break the rule
above. A scalar that is not finite is **left out of that message**, and an array with any
non-finite element is left out whole; the message's ``nonfinite`` list names what was left
out (dotted paths such as ``"track_err_rot"`` or ``"extra.min_max_rate"``). Plots show a gap
there; a reader that needs the value gets NaN back by reading ``nonfinite``.

Matrices are flattened row-major (the description states the shape).
"""

from __future__ import annotations

import ast
import dataclasses
import inspect
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
import orjson

from .record import StepRecord

__all__ = ["TOPIC_FIELDS", "METRICS_TOPIC", "JsonChannel", "json_channels", "record_field_docs", "NONFINITE_KEY"]

# Which record fields each topic carries (in this order). Fields listed nowhere and not in
# NOT_PUBLISHED go to METRICS_TOPIC. ``base_twist`` is in both state and momentum on purpose:
# momentum checks read predicted and actual base twist from one message.
TOPIC_FIELDS: dict[str, tuple[str, ...]] = {
    "/mjspace/state": (
        "qpos",
        "qvel",
        "base_pos",
        "base_quat",
        "base_twist",
        "theta",
        "thetadot",
        "target_pos",
        "target_quat",
        "target_twist",
    ),
    "/mjspace/command": (
        "command",
        "controller",
        "solver_status",
        "solver_iterations",
        "equality_miss",
        "relaxed",
        "damping",
        "control_time",
    ),
    "/mjspace/metrics": (
        "mw",
        "ms",
        "track_err_pos",
        "track_err_rot",
        "weld_err_pos",
        "weld_err_rot",
        "target_pos_des",
        "target_quat_des",
        "target_twist_des",
    ),
    "/mjspace/momentum": ("momentum_plant", "momentum_model", "base_twist_pred", "base_twist"),
}
METRICS_TOPIC = "/mjspace/metrics"
# step and time head every message; body poses are on /tf; the 6x6 manipulability matrix is
# drawn in Rerun (its ellipsoid) and its 36 numbers would double the metrics message.
NOT_PUBLISHED = ("step", "time", "body_pos", "body_quat", "manip_matrix")
NONFINITE_KEY = "nonfinite"

_TITLES = {
    "/mjspace/state": ("mjspace.State", "Plant state at one control step."),
    "/mjspace/command": ("mjspace.Command", "Controller output at one control step."),
    "/mjspace/metrics": (
        "mjspace.Metrics",
        "Manipulability, tracking and weld errors, the reference, and further per-step figures at one control step.",
    ),
    "/mjspace/momentum": (
        "mjspace.Momentum",
        "Momentum validation: [P (kg m/s); L (N m s)], L about the system centre of mass.",
    ),
}


def record_field_docs(record_type: type = StepRecord) -> dict[str, str]:
    """Each record field's trailing comment in its class source (record.py is the one place they live).

    Classes along the MRO whose source cannot be read (made at run time) add no descriptions.
    """
    docs: dict[str, str] = {}
    for cls in reversed(record_type.__mro__):
        if not dataclasses.is_dataclass(cls):
            continue
        try:
            src = inspect.getsource(cls)
        except (OSError, TypeError):
            continue
        src = inspect.cleandoc("\n" + src) if src.startswith((" ", "\t")) else src
        lines = src.splitlines()
        for node in ast.walk(ast.parse(src)):
            if isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name):
                line = lines[node.lineno - 1]
                if "#" in line:
                    docs[node.target.id] = line.split("#", 1)[1].strip()
    return docs


def _topic_of(name: str) -> str:
    for topic, fields in TOPIC_FIELDS.items():
        if name in fields:
            return topic
    return METRICS_TOPIC


# -- schema from a value -------------------------------------------------------------------


def _schema_of(value: Any, desc: str) -> dict | None:
    """JSON schema of one value (Foxglove's rules), or None for a value that cannot be typed."""
    out: dict[str, Any]
    if isinstance(value, (bool, np.bool_)):
        out = {"type": "boolean"}
    elif isinstance(value, (int, np.integer)):
        out = {"type": "integer"}
    elif isinstance(value, (float, np.floating)):
        out = {"type": "number"}
    elif isinstance(value, str):
        out = {"type": "string"}
    elif isinstance(value, np.ndarray) or isinstance(value, (list, tuple)):
        a = np.asarray(value)
        if a.dtype.kind not in "biuf":
            return None
        item = "boolean" if a.dtype.kind == "b" else ("integer" if a.dtype.kind in "iu" else "number")
        out = {"type": "array", "items": {"type": item}}
        if a.ndim > 1:
            desc = f"{desc} (shape {a.shape}, row-major)".strip()
        if a.size:
            out["minItems"] = out["maxItems"] = int(a.size)
    elif isinstance(value, dict):
        props = {}
        for k, v in value.items():
            s = _schema_of(v, "")
            if s is not None:
                props[str(k)] = s
        out = {"type": "object", "properties": props}
    else:
        return None
    if desc:
        out["description"] = desc
    return out


# -- one message from a record ---------------------------------------------------------------

_Putter = Callable[[dict, Any, list], None]


def _putter(key: str, schema: dict, checked: bool = True) -> _Putter:
    """A function writing one value into a message dict, or naming it in ``nonfinite``; not
    `checked`: arrays of numbers written as they are (orjson writes a non-finite number as null)."""
    kind = schema["type"]
    if kind == "number":

        def put(msg: dict, v: Any, bad: list, key: str = key) -> None:
            v = float(v)
            if math.isfinite(v):
                msg[key] = v
            else:
                bad.append(key)
    elif kind == "array" and schema["items"]["type"] == "number" and not checked:

        def put(msg: dict, v: Any, bad: list, key: str = key) -> None:
            msg[key] = np.ascontiguousarray(v, dtype=np.float64).ravel()
    elif kind == "array" and schema["items"]["type"] == "number":

        def put(msg: dict, v: Any, bad: list, key: str = key) -> None:
            a = np.ascontiguousarray(v, dtype=np.float64).ravel()  # orjson writes C-contiguous float64 as is
            if np.isfinite(a).all():
                msg[key] = a
            else:
                bad.append(key)
    elif kind == "array":

        def put(msg: dict, v: Any, bad: list, key: str = key) -> None:
            msg[key] = np.asarray(v).ravel().tolist()
    elif kind == "integer":

        def put(msg: dict, v: Any, bad: list, key: str = key) -> None:
            msg[key] = int(v)
    elif kind == "boolean":

        def put(msg: dict, v: Any, bad: list, key: str = key) -> None:
            msg[key] = bool(v)
    elif kind == "string":

        def put(msg: dict, v: Any, bad: list, key: str = key) -> None:
            msg[key] = str(v)
    else:  # object: its own putters, nonfinite paths prefixed with the key
        subs = {k: _putter(k, s, checked) for k, s in schema["properties"].items()}

        def put(msg: dict, v: Any, bad: list, key: str = key) -> None:
            inner: dict = {}
            inner_bad: list = []
            for k, p in subs.items():
                if k in v:
                    p(inner, v[k], inner_bad)
            msg[key] = inner
            bad.extend(f"{key}.{b}" for b in inner_bad)

    return put


Derived = tuple[str, dict, Callable[[StepRecord], Any]]  # (key, schema, value of a record)


@dataclass
class JsonChannel:
    """One JSON topic: its schema and how to build its message from a record."""

    topic: str
    schema: dict
    fields: list[tuple[str, _Putter]]
    derived: list[tuple[str, _Putter, Callable[[StepRecord], Any]]]
    # the same putters with the arrays unchecked: encode's first try (their message is message()'s
    # when every array is finite)
    fast_fields: list[tuple[str, _Putter]] = dataclasses.field(default_factory=list)
    fast_derived: list[tuple[str, _Putter, Callable[[StepRecord], Any]]] = dataclasses.field(default_factory=list)

    @property
    def schema_name(self) -> str:
        return self.schema["title"]

    def message(self, rec: StepRecord) -> dict:
        return self._message(rec, self.fields, self.derived)

    @staticmethod
    def _message(rec: StepRecord, fields: list, derived: list) -> dict:
        msg: dict[str, Any] = {"step": int(rec.step), "time": float(rec.time)}
        bad: list[str] = []
        for name, put in fields:
            put(msg, getattr(rec, name), bad)
        for _key, put, fn in derived:
            put(msg, fn(rec), bad)
        msg[NONFINITE_KEY] = bad
        return msg

    def encode(self, rec: StepRecord) -> bytes:
        """message(rec) as JSON bytes. orjson: floats in shortest round-trip form, like json's repr,
        at about 2 us instead of 50 us for a 110-number message (measured).

        First without the arrays' finiteness checks (a third of the cost of a message: one numpy
        call per array; scalars are checked either way): orjson writes a non-finite number as
        null, and with no null in the bytes every array was finite, so the message is
        message(rec)'s, byte for byte; a null anywhere (a non-finite element, or the text in a
        string) and the checked message is encoded instead."""
        data = orjson.dumps(self._message(rec, self.fast_fields, self.fast_derived), option=orjson.OPT_SERIALIZE_NUMPY)
        if b"null" not in data:
            return data
        return orjson.dumps(self.message(rec), option=orjson.OPT_SERIALIZE_NUMPY)


def json_channels(first: StepRecord, derived: dict[str, list[Derived]] | None = None) -> list[JsonChannel]:
    """The JSON channels, their schemas derived from the first record's fields and values.

    A field whose first value cannot be typed (None, an object) is left out and named in the
    schema's description. The same schemas hold for every later record of the run.
    ``derived``: further numbers per topic computed from each record by the caller.
    """
    derived = derived or {}
    docs = record_field_docs(type(first))
    per_topic: dict[str, list[tuple[str, dict]]] = {t: [] for t in TOPIC_FIELDS}
    skipped: dict[str, list[str]] = {t: [] for t in TOPIC_FIELDS}
    for f in dataclasses.fields(type(first)):
        if f.name in NOT_PUBLISHED:
            continue
        topics = [t for t, names in TOPIC_FIELDS.items() if f.name in names] or [_topic_of(f.name)]
        value = getattr(first, f.name)
        schema = _schema_of(value, docs.get(f.name, ""))
        for t in topics:
            if schema is None:
                skipped[t].append(f.name)
            else:
                per_topic[t].append((f.name, schema))
    out = []
    for topic, entries in per_topic.items():
        order = {n: i for i, n in enumerate(TOPIC_FIELDS[topic])}
        entries.sort(key=lambda e: order.get(e[0], len(order)))
        title, desc = _TITLES[topic]
        desc += (
            " Vectors in the inertial frame unless stated; quaternions [w, x, y, z]; twists [v; w]. "
            f"Non-finite numbers are left out and named in '{NONFINITE_KEY}'."
        )
        if skipped[topic]:
            desc += f" Fields without a JSON type, not published: {', '.join(skipped[topic])}."
        props: dict[str, Any] = {
            "step": {"type": "integer", "description": "control step index, 0-based"},
            "time": {"type": "number", "description": "simulation time [s]"},
        }
        props.update({name: s for name, s in entries})
        props.update({key: sch for key, sch, _fn in derived.get(topic, [])})
        props[NONFINITE_KEY] = {
            "type": "array",
            "items": {"type": "string"},
            "description": "fields of this message left out because they were NaN or inf",
        }
        schema = {
            "$schema": "https://json-schema.org/draft/2020-12/schema",
            "title": title,
            "description": desc,
            "type": "object",
            "properties": props,
            "required": ["step", "time", NONFINITE_KEY],
        }
        out.append(
            JsonChannel(
                topic,
                schema,
                [(name, _putter(name, s)) for name, s in entries],
                [(key, _putter(key, sch), fn) for key, sch, fn in derived.get(topic, [])],
                [(name, _putter(name, s, checked=False)) for name, s in entries],
                [(key, _putter(key, sch, checked=False), fn) for key, sch, fn in derived.get(topic, [])],
            )
        )
    return out
