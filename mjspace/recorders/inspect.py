"""``mjspace inspect RUN_DIR | FILE.mcap | FILE.rrd``: what a run's logs hold, as text or JSON.

- The MCAP: channels with their schema names, encodings and message counts, the time span,
  the attachments and metadata records. A file whose writer was killed has no summary
  section: it is then scanned with a non-seeking reader and the report says so.
- The .rrd: recordings, blueprints, every entity with its row counts (static / temporal)
  and archetypes, the timelines with their ranges.
- The whole ``summary.json`` (beside the logs, else the copy attached to the MCAP), grouped:
  outcome, tracking, momentum, validation, run (parameters, plant, versions, timing).
"""

from __future__ import annotations

import json
from collections import Counter
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import LogError
from .run_folder import MCAP as MCAP_NAME
from .run_folder import RRD as RRD_NAME
from .run_folder import SUMMARY as SUMMARY_NAME

__all__ = ["inspect", "inspect_report", "format_report", "find_mcap", "SUMMARY_GROUPS"]

# summary.json's top-level keys by group; keys named nowhere go to "run"
SUMMARY_GROUPS = {
    "outcome": (
        "scenario",
        "controller",
        "index",
        "ended",
        "verdict",
        "failed",
        "valid",  # summaries older than the verdict
        "invalid_reason",
        "stopped_at",
        "steps",
        "sim_time",
        "recorder_errors",
    ),
    "tracking": ("tracking", "manipulability", "joint_rates", "solver"),
    "momentum": ("momentum", "welds"),
    "validation": ("validation",),
    "run": ("parameters", "plant", "versions", "timing", "summary_version"),
}


def _find(path: Path) -> tuple[Path | None, Path | None, Path]:
    """(mcap, rrd, folder) meant by a run folder or a file path, or LogError."""
    if not path.exists():
        raise LogError(f"{path}: no such run folder (give a run folder, an .mcap or an .rrd file)")
    if path.is_file():
        if path.suffix == ".rrd":
            return None, path, path.parent
        return path, None, path.parent
    mcap = path / MCAP_NAME if (path / MCAP_NAME).is_file() else None
    if mcap is None and len(found := sorted(path.glob("*.mcap"))) == 1:
        mcap = found[0]
    rrd = path / RRD_NAME if (path / RRD_NAME).is_file() else None
    if mcap is None and rrd is None:
        listing = ", ".join(sorted(x.name for x in path.iterdir())[:12]) or "empty"
        raise LogError(f"{path}: no {MCAP_NAME} or {RRD_NAME} in this folder (it holds: {listing})")
    return mcap, rrd, path


def find_mcap(path: str | Path) -> Path:
    """The MCAP file meant by a run folder or a file path, or LogError (exit 2)."""
    mcap, _rrd, folder = _find(Path(path))
    if mcap is None:
        raise LogError(f"{folder}: no {MCAP_NAME} in this folder")
    return mcap


def _scan(path: Path) -> dict[str, Any]:
    """Read a file front to back (works on a file whose writer was killed)."""
    from mcap.exceptions import McapError
    from mcap.records import Attachment, Channel, Message, Metadata, Schema
    from mcap.stream_reader import StreamReader

    schemas: dict = {}
    channels: dict = {}
    counts: Counter = Counter()
    t_min = t_max = None
    attachments, metadata = [], []
    truncated = False
    with open(path, "rb") as f:
        reader = StreamReader(f)
        try:
            for r in reader.records:
                if isinstance(r, Schema):
                    schemas[r.id] = r
                elif isinstance(r, Channel):
                    channels[r.id] = r
                elif isinstance(r, Message):
                    counts[r.channel_id] += 1
                    t_min = r.log_time if t_min is None else min(t_min, r.log_time)
                    t_max = r.log_time if t_max is None else max(t_max, r.log_time)
                elif isinstance(r, Attachment):
                    attachments.append((r.name, r.media_type, len(r.data), r.data))
                elif isinstance(r, Metadata):
                    metadata.append((r.name, dict(r.metadata)))
        except (McapError, EOFError, ValueError):  # the end of a truncated file
            truncated = True
    return {
        "schemas": schemas,
        "channels": channels,
        "counts": counts,
        "t_min": t_min,
        "t_max": t_max,
        "attachments": attachments,
        "metadata": metadata,
        "complete": not truncated,
        "library": "",
    }


def _read_summary(path: Path) -> dict[str, Any] | None:
    """Counts from the summary section, or None if the file has none (writer killed)."""
    from mcap.exceptions import McapError
    from mcap.reader import make_reader

    try:
        with open(path, "rb") as f:
            reader = make_reader(f)
            header = reader.get_header()
            summary = reader.get_summary()
            if summary is None:
                return None
            if summary.statistics is None:  # a finished file without statistics: count by scanning
                return {"scan": True, "library": header.library}
            st = summary.statistics
            attachments = []
            for a in reader.iter_attachments():
                attachments.append((a.name, a.media_type, len(a.data), a.data))
            metadata = [(m.name, dict(m.metadata)) for m in reader.iter_metadata()]
    except (McapError, EOFError, ValueError, OSError, KeyError, IndexError):
        return None
    return {
        "schemas": summary.schemas,
        "channels": summary.channels,
        "counts": Counter(st.channel_message_counts),
        "t_min": st.message_start_time if st.message_count else None,
        "t_max": st.message_end_time if st.message_count else None,
        "attachments": attachments,
        "metadata": metadata,
        "complete": True,
        "library": header.library,
    }


def _flat(d: Any, prefix: str = "") -> list[tuple[str, Any]]:
    """Every leaf of a summary value, nested keys joined with '.', list items as [i]."""
    if isinstance(d, dict):
        out = []
        for k, v in d.items():
            out += _flat(v, f"{prefix}.{k}" if prefix else str(k))
        return out or [(prefix, {})]
    if isinstance(d, (list, tuple)):
        if all(isinstance(x, (int, float, str, bool)) or x is None for x in d):
            return [(prefix, list(d))]
        out = []
        for i, v in enumerate(d):
            out += _flat(v, f"{prefix}[{i}]")
        return out
    return [(prefix, d)]


def _fmt(v: Any) -> str:
    if isinstance(v, float):
        return f"{v:.6g}"
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_fmt(x) for x in v) + "]"
    return str(v)


def _size(n: float) -> str:
    for unit in ("B", "KB", "MB", "GB"):
        if n < 1024 or unit == "GB":
            return f"{n:.0f} {unit}" if unit == "B" else f"{n:.1f} {unit}"
        n /= 1024
    return f"{n} B"


def _mcap_report(mcap_path: Path) -> dict[str, Any]:
    try:
        with open(mcap_path, "rb") as f:
            magic = f.read(8)
    except OSError as exc:
        raise LogError(f"{mcap_path}: cannot read: {exc.strerror or exc}") from exc
    if magic != b"\x89MCAP0\r\n":
        raise LogError(f"{mcap_path}: not an MCAP file (it does not start with the MCAP magic bytes)")
    info = _read_summary(mcap_path)
    if info is None:
        info = _scan(mcap_path)
        info["complete"] = False
    elif info.get("scan"):
        library = info["library"]
        info = _scan(mcap_path)
        info["library"] = library
    names = {sid: s.name for sid, s in info["schemas"].items()}
    t0, t1 = info["t_min"], info["t_max"]
    return {
        "path": str(mcap_path),
        "bytes": mcap_path.stat().st_size,
        "complete": info["complete"],
        "library": info["library"],
        "messages": sum(info["counts"].values()),
        "time_s": None if t0 is None else [t0 / 1e9, t1 / 1e9],
        "channels": [
            {
                "topic": c.topic,
                "schema": names.get(c.schema_id, "-"),
                "encoding": c.message_encoding,
                "messages": info["counts"].get(c.id, 0),
            }
            for c in sorted(info["channels"].values(), key=lambda c: c.topic)
        ],
        "attachments": [{"name": n, "media_type": m, "bytes": s} for n, m, s, _d in info["attachments"]],
        "metadata": {name: md for name, md in info["metadata"]},
        "_attached_summary": next((d for n, _m, _s, d in info["attachments"] if n == SUMMARY_NAME), None),
    }


def _rrd_report(rrd_path: Path) -> dict[str, Any]:
    import warnings

    from rerun.chunk import RrdReader

    try:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            reader = RrdReader(rrd_path)
            recordings = reader.recordings()
            n_blueprints = len(reader.blueprints())
            store = reader.stream().collect()
    except Exception as exc:  # the reader raises plain exceptions for a file that is not an .rrd
        raise LogError(f"{rrd_path}: not a readable Rerun file ({exc})") from exc
    entities: dict[str, dict[str, Any]] = {}
    timelines: dict[str, list] = {}
    for c in store.stream():
        e = entities.setdefault(c.entity_path, {"static_rows": 0, "rows": 0, "archetypes": set()})
        e["static_rows" if c.is_static else "rows"] += c.num_rows
        rb = c.to_record_batch()
        e["archetypes"].update(n.split(":", 1)[0] for n in rb.schema.names if ":" in n and not n.startswith("rerun."))
        for tl in c.timeline_names:
            col = rb.column(tl).to_numpy(zero_copy_only=False)
            vals = col.astype("timedelta64[ns]").astype(np.int64) if col.dtype.kind == "m" else col.astype(np.int64)
            lo, hi = int(vals.min()), int(vals.max())
            kind = "duration" if col.dtype.kind == "m" else "sequence"
            cur = timelines.setdefault(tl, [kind, lo, hi])
            cur[1], cur[2] = min(cur[1], lo), max(cur[2], hi)
    return {
        "path": str(rrd_path),
        "bytes": rrd_path.stat().st_size,
        "complete": not any("footer" in str(w.message) for w in caught),
        "recordings": [{"application_id": r.application_id, "recording_id": r.recording_id} for r in recordings],
        "blueprints": n_blueprints,
        "timelines": {
            k: {
                "kind": v[0],
                "min": v[1] / 1e9 if v[0] == "duration" else v[1],
                "max": v[2] / 1e9 if v[0] == "duration" else v[2],
            }
            for k, v in sorted(timelines.items())
        },
        "entities": [
            {"path": p, "rows": e["rows"], "static_rows": e["static_rows"], "archetypes": sorted(e["archetypes"])}
            for p, e in sorted(entities.items())
        ],
    }


def _collapse_numbered(entities: list[dict]) -> list[dict]:
    """Siblings named by number (the Rerun trail's segments, ``.../actual/0000``...) as one row
    ``.../actual/<0000..0359>`` with their rows summed; the JSON report keeps every entity."""
    out: list[dict] = []
    for e in entities:
        parent, _, last = e["path"].rpartition("/")
        prev = out[-1] if out else None
        if last.isdigit() and prev is not None and prev.get("_parent") == parent:
            prev["rows"] += e["rows"]
            prev["static_rows"] += e["static_rows"]
            prev["archetypes"] = sorted(set(prev["archetypes"]) | set(e["archetypes"]))
            prev["path"] = f"{parent}/<{prev['_first']}..{last}>"
        elif last.isdigit():
            out.append({**e, "_parent": parent, "_first": last})
        else:
            out.append(e)
    return out


def _grouped(summary: dict) -> dict[str, dict[str, Any]]:
    named = {k: g for g, keys in SUMMARY_GROUPS.items() for k in keys}
    out: dict[str, dict[str, Any]] = {g: {} for g in SUMMARY_GROUPS}
    for k, v in summary.items():
        out[named.get(k, "run")][k] = v
    return {g: v for g, v in out.items() if v}


def inspect_report(path: str | Path) -> dict[str, Any]:
    """What the run's logs and summary hold, as a JSON-ready dict; LogError if unreadable."""
    mcap_path, rrd_path, folder = _find(Path(path))
    mcap = _mcap_report(mcap_path) if mcap_path is not None else None
    attached = mcap.pop("_attached_summary") if mcap is not None else None
    rrd = _rrd_report(rrd_path) if rrd_path is not None and (mcap_path is None or Path(path).is_dir()) else None
    summary, source, problem = None, None, None
    beside = folder / SUMMARY_NAME
    if beside.is_file():
        try:
            summary, source = json.loads(beside.read_text()), str(beside)
        except (OSError, ValueError) as exc:
            problem = f"{beside}: unreadable ({exc})"
    if summary is None and attached is not None:
        try:
            summary, source = json.loads(attached), f"{SUMMARY_NAME} attached to the MCAP"
        except ValueError:
            pass
    return {
        "mcap": mcap,
        "rrd": rrd,
        "summary_source": source,
        "summary_problem": problem,
        "summary": None if summary is None else _grouped(summary),
    }


def format_report(rep: dict[str, Any]) -> str:
    """The report as text: both logs, then every summary figure by group."""
    lines: list[str] = []
    m = rep["mcap"]
    if m is not None:
        lines.append(f"{m['path']}  ({_size(m['bytes'])})")
        if not m["complete"]:
            lines.append(
                "  INCOMPLETE: no summary section (the writer did not finish, e.g. it was killed); "
                "counts below come from scanning the completed chunks"
            )
        if m["library"]:
            lines.append(f"  written by: {m['library']}")
        if m["time_s"] is None:
            lines.append("  messages: 0")
        else:
            t0, t1 = m["time_s"]
            lines.append(f"  messages: {m['messages']}   time {t0:.3f} .. {t1:.3f} s   duration {t1 - t0:.3f} s")
        if m["channels"]:
            w = max(len(c["topic"]) for c in m["channels"])
            ws = max([len(c["schema"]) for c in m["channels"]] + [6])
            lines.append("  channels:")
            lines.append(f"    {'topic':<{w}}  {'schema':<{ws}}  {'encoding':<9}  messages")
            for c in m["channels"]:
                lines.append(f"    {c['topic']:<{w}}  {c['schema']:<{ws}}  {c['encoding']:<9}  {c['messages']}")
        if m["attachments"]:
            lines.append("  attachments: " + ", ".join(f"{a['name']} ({_size(a['bytes'])})" for a in m["attachments"]))
        for name, md in m["metadata"].items():
            lines.append(f"  metadata '{name}': {len(md)} keys")
            lines += [f"    {k} = {v}" for k, v in md.items()]
    r = rep["rrd"]
    if r is not None:
        lines.append(f"{r['path']}  ({_size(r['bytes'])})")
        if not r["complete"]:
            lines.append("  INCOMPLETE: no footer (the writer did not finish); every flushed batch is readable")
        for rec in r["recordings"]:
            lines.append(
                f"  recording: application {rec['application_id']}, id {rec['recording_id']}; "
                f"blueprints: {r['blueprints']}"
            )
        for tl, v in r["timelines"].items():
            unit = " s" if v["kind"] == "duration" else ""
            lines.append(f"  timeline {tl} ({v['kind']}): {v['min']:g} .. {v['max']:g}{unit}")
        if r["entities"]:
            shown = _collapse_numbered(r["entities"])
            w = max(len(e["path"]) for e in shown)
            lines.append(f"  entities: {len(r['entities'])}")
            lines.append(f"    {'entity':<{w}}  {'rows':>6}  {'static':>6}  archetypes")
            for e in shown:
                lines.append(
                    f"    {e['path']:<{w}}  {e['rows']:>6}  {e['static_rows']:>6}  {', '.join(e['archetypes'])}"
                )
    if rep["summary_problem"]:
        lines.append(f"  {rep['summary_problem']}")
    if rep["summary"] is not None:
        lines.append(f"summary ({rep['summary_source']}):")
        for group, content in rep["summary"].items():
            lines.append(f"  {group}:")
            lines += [f"    {k}: {_fmt(v)}" for k, v in _flat(content)]
    return "\n".join(lines)


def inspect(path: str | Path) -> str:
    """A text report of a run's logs and summary; LogError if unreadable."""
    return format_report(inspect_report(path))
