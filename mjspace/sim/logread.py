"""Read a run folder's files back for validation, tolerantly, and say plainly when one is broken.

A missing, corrupt or truncated file is a :class:`~mjspace.errors.LogError` naming the file
(exit 2), never a traceback. ``run.mcap`` is read front to back, so a file whose writer was
killed gives every state that was flushed, and says where it ends. JSON fields are read by
name (``/mjspace/state``: ``time``, ``qpos``, ``qvel``); a null or a non-number is NaN, and so
is a field the writer left out and named in the message's ``nonfinite`` list (a NaN or inf
value; for an array, every element).
"""

from __future__ import annotations

import json
import zipfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import LogError
from ..recorders import run_folder

__all__ = [
    "McapLog",
    "read_mcap",
    "read_npz",
    "read_summary",
    "NPZ_NAME",
    "MCAP_NAME",
    "SUMMARY_NAME",
    "SCENARIO_NAME",
    "MJCF_ATTACHMENT",
]

# the run folder's names (one list, in recorders/run_folder.py)
NPZ_NAME, MCAP_NAME, SUMMARY_NAME, SCENARIO_NAME = (
    run_folder.TIMESERIES,
    run_folder.MCAP,
    run_folder.SUMMARY,
    run_folder.SCENARIO,
)
MJCF_ATTACHMENT = run_folder.ROBOT_ATTACHMENT
_TOPICS = ("/mjspace/state", "/mjspace/momentum", "/mjspace/metrics")


def _num(x) -> float:
    try:
        return float(x) if x is not None else float("nan")
    except (TypeError, ValueError):
        return float("nan")


def _vec(x) -> list[float]:
    return [_num(v) for v in x] if isinstance(x, list) else []


@dataclass
class McapLog:
    """What validation needs from run.mcap, per logged step (in log order)."""

    path: Path
    complete: bool  # the file ends with its footer (False: the writer was stopped, or the file was cut)
    steps: list[int] = field(default_factory=list)
    time: list[float] = field(default_factory=list)
    qpos: list[list[float]] = field(default_factory=list)
    qvel: list[list[float]] = field(default_factory=list)
    # stored figures by step: {step: {row name: value}}
    stored: dict[int, dict] = field(default_factory=dict)
    attachments: dict[str, bytes] = field(default_factory=dict)
    problem: str = ""  # what ended the read early

    def arrays(self) -> dict[str, np.ndarray]:
        n = min(len(self.steps), len(self.qpos), len(self.qvel), len(self.time))
        try:
            return {
                "step": np.asarray(self.steps[:n], dtype=int),
                "time": np.asarray(self.time[:n], float),
                "qpos": np.asarray(self.qpos[:n], float),
                "qvel": np.asarray(self.qvel[:n], float),
            }
        except ValueError as exc:  # ragged: a state message of another length
            raise LogError(f"{self.path}: the logged qpos/qvel do not all have the same length ({exc})") from None


def _restore_nonfinite(d: dict, sizes: dict[str, int]) -> None:
    """Put NaN back for the fields the writer left out as non-finite: a scalar, or an array of
    the length that field had in an earlier message (`sizes`, updated here)."""
    for path in d.get("nonfinite") or ():
        *outer, key = str(path).split(".")
        node = d
        for part in outer:
            node = node.setdefault(part, {}) if isinstance(node.get(part, {}), dict) else {}
        if key not in node:
            n = sizes.get(str(path))
            node[key] = [float("nan")] * n if n else float("nan")
    for k, v in d.items():
        if isinstance(v, list):
            sizes[k] = len(v)
        elif isinstance(v, dict):  # e.g. extra.base_twist_pred_controller
            sizes.update({f"{k}.{kk}": len(vv) for kk, vv in v.items() if isinstance(vv, list)})


def _stored_from(topic: str, d: dict) -> dict:
    if topic == "/mjspace/momentum":
        return {k: _vec(d.get(k)) for k in ("momentum_plant", "momentum_model", "base_twist_pred") if k in d}
    raw = d.get("extra")
    extra: dict = raw if isinstance(raw, dict) else {}
    out: dict[str, float | list[float]] = {k: _num(d.get(k)) for k in ("weld_err_pos", "weld_err_rot") if k in d}
    if "momentum_scale" in extra:
        out["momentum_scale"] = _num(extra["momentum_scale"])
    if "base_twist_pred_controller" in extra:
        out["base_twist_pred_controller"] = _vec(extra["base_twist_pred_controller"])
    return out


def read_mcap(path: Path) -> McapLog:
    """The logged states, stored figures and attachments of an MCAP file, as far as it is readable."""
    from mcap.exceptions import McapError
    from mcap.records import Attachment, Channel, Footer, Message
    from mcap.stream_reader import StreamReader

    log = McapLog(path=path, complete=False)
    channels: dict[int, str] = {}
    sizes: dict[str, dict[str, int]] = {t: {} for t in _TOPICS}  # array lengths seen, per topic
    try:
        f = open(path, "rb")
    except OSError as exc:
        raise LogError(f"{path}: cannot be read ({exc.strerror or exc})") from None
    with f:
        try:
            for r in StreamReader(f).records:
                if isinstance(r, Channel):
                    channels[r.id] = r.topic
                elif isinstance(r, Message):
                    topic = channels.get(r.channel_id)
                    if topic not in _TOPICS:
                        continue
                    d = json.loads(r.data)
                    if not isinstance(d, dict):
                        raise ValueError(f"a {topic} message is not a JSON object")
                    _restore_nonfinite(d, sizes[str(topic)])
                    step = int(d.get("step", r.sequence))
                    if topic == "/mjspace/state":
                        log.steps.append(step)
                        log.time.append(_num(d.get("time", r.log_time * 1e-9)))
                        log.qpos.append(_vec(d.get("qpos")))
                        log.qvel.append(_vec(d.get("qvel")))
                    else:
                        log.stored.setdefault(step, {}).update(_stored_from(topic, d))
                elif isinstance(r, Attachment):
                    log.attachments[r.name] = bytes(r.data)
                elif isinstance(r, Footer):
                    log.complete = True
        except (McapError, EOFError, ValueError, KeyError, TypeError, UnicodeDecodeError) as exc:
            log.problem = f"{type(exc).__name__}: {exc}"
    if not log.steps and not log.complete and not log.attachments:
        raise LogError(f"{path}: not a readable MCAP file ({log.problem or 'no records'})")
    return log


def read_npz(path: Path) -> dict[str, np.ndarray]:
    """Every array of timeseries.npz (LogError naming the file when it is corrupt or truncated)."""
    try:
        with np.load(path, allow_pickle=False) as z:
            return {k: z[k] for k in z.files}
    except (OSError, ValueError, EOFError, zipfile.BadZipFile, KeyError) as exc:
        raise LogError(
            f"{path}: corrupt or truncated ({type(exc).__name__}: {exc}); a run writes it when the run "
            "ends, so the run may have been killed: validate its run.mcap alone"
        ) from None


def read_summary(path: Path) -> dict | None:
    """summary.json, or None when absent (LogError when it is not JSON)."""
    if not path.exists():
        return None
    try:
        data = json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        raise LogError(f"{path}: not a readable summary ({type(exc).__name__}: {exc})") from None
    if not isinstance(data, dict):
        raise LogError(f"{path}: not a summary (a JSON object was expected)")
    return data
