"""``mjspace inspect RUN_DIR_OR_MCAP``: what a run's MCAP holds, as text.

Channels with their schema names, encodings and message counts, the time span, the
attachments and metadata records, and the key figures of ``summary.json`` when it sits
beside the MCAP (else the copy attached inside the MCAP, if any). A file whose writer
was killed has no summary section: it is then scanned with a non-seeking reader and the
report says so.
"""

from __future__ import annotations

import json
from collections import Counter
from pathlib import Path
from typing import Any

from ..errors import LogError
from .run_folder import MCAP, SUMMARY

__all__ = ["inspect", "find_mcap"]

_MAX_SUMMARY_LINES = 40


def find_mcap(path: str | Path) -> Path:
    """The MCAP file meant by a run folder or a file path, or LogError (exit 2)."""
    p = Path(path)
    if not p.exists():
        raise LogError(f"{p}: no such run folder (give a run folder holding {MCAP}, or an .mcap file)")
    if p.is_dir():
        f = p / MCAP
        if f.is_file():
            return f
        found = sorted(p.glob("*.mcap"))
        if len(found) == 1:
            return found[0]
        listing = ", ".join(sorted(x.name for x in p.iterdir())[:12]) or "empty"
        raise LogError(f"{p}: no {MCAP} in this folder (it holds: {listing})")
    return p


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


def _figures(d: Any, prefix: str = "", out: list | None = None, depth: int = 0) -> list[tuple[str, Any]]:
    """Scalar entries of a summary dict, nested keys joined with '.', lists shown when short."""
    out = [] if out is None else out
    if isinstance(d, dict):
        for k, v in d.items():
            key = f"{prefix}{k}"
            if isinstance(v, dict) and depth < 2:
                _figures(v, key + ".", out, depth + 1)
            elif isinstance(v, (list, tuple)):
                if len(v) <= 6 and all(isinstance(x, (int, float, str, bool)) or x is None for x in v):
                    out.append((key, v))
            else:
                out.append((key, v))
    return out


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


def inspect(path: str | Path) -> str:
    """A text report of a run's MCAP (and its summary.json); LogError if unreadable."""
    mcap_path = find_mcap(path)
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

    lines = [f"{mcap_path}  ({_size(mcap_path.stat().st_size)})"]
    if not info["complete"]:
        lines.append(
            "  INCOMPLETE: no summary section (the writer did not finish, e.g. it was killed); "
            "counts below come from scanning the completed chunks"
        )
    if info["library"]:
        lines.append(f"  written by: {info['library']}")
    t0, t1 = info["t_min"], info["t_max"]
    total = sum(info["counts"].values())
    if t0 is None:
        lines.append("  messages: 0")
    else:
        lines.append(
            f"  messages: {total}   time {t0 / 1e9:.3f} .. {t1 / 1e9:.3f} s   duration {(t1 - t0) / 1e9:.3f} s"
        )

    chans = sorted(info["channels"].values(), key=lambda c: c.topic)
    if chans:
        w = max(len(c.topic) for c in chans)
        names = {sid: s.name for sid, s in info["schemas"].items()}
        ws = max([len(names.get(c.schema_id, "-")) for c in chans] + [6])
        lines.append("  channels:")
        lines.append(f"    {'topic':<{w}}  {'schema':<{ws}}  {'encoding':<9}  messages")
        for c in chans:
            lines.append(
                f"    {c.topic:<{w}}  {names.get(c.schema_id, '-'):<{ws}}  {c.message_encoding:<9}  "
                f"{info['counts'].get(c.id, 0)}"
            )
    if info["attachments"]:
        lines.append("  attachments: " + ", ".join(f"{n} ({_size(s)})" for n, _m, s, _d in info["attachments"]))
    for name, md in info["metadata"]:
        lines.append(f"  metadata '{name}': {len(md)} keys")
        for k in list(md)[:20]:
            lines.append(f"    {k} = {md[k]}")
        if len(md) > 20:
            lines.append(f"    ... {len(md) - 20} more")

    summary, source = None, None
    beside = mcap_path.parent / SUMMARY
    if beside.is_file():
        try:
            summary, source = json.loads(beside.read_text()), str(beside)
        except (OSError, ValueError) as exc:
            lines.append(f"  {beside}: unreadable ({exc})")
    if summary is None:
        for n, _m, _s, data in info["attachments"]:
            if n == SUMMARY:
                try:
                    summary, source = json.loads(data), f"{SUMMARY} attached to the MCAP"
                except ValueError:
                    pass
    if summary is not None:
        lines.append(f"  summary ({source}):")
        figs = _figures(summary)
        for k, v in figs[:_MAX_SUMMARY_LINES]:
            lines.append(f"    {k}: {_fmt(v)}")
        if len(figs) > _MAX_SUMMARY_LINES:
            lines.append(f"    ... {len(figs) - _MAX_SUMMARY_LINES} more")
    return "\n".join(lines)
