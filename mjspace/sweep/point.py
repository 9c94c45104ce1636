"""One sweep point on a worker: run it into its folder and return its table row (never raises).

A point is identified by a hash of what decides its result: the resolved scenario (every
field, as TOML), the code version (a hash of the sources and the MJCF), the model files
it runs on, its repeat index (and, for a random draw that repeats an earlier point, which
copy it is). A rerun of a sweep skips the points whose key already has
a row; a change of code gives new keys, so nothing stale is reused.
"""

from __future__ import annotations

import functools
import hashlib
import json
import os
import shutil
import socket
import sys
import time
import traceback
from collections.abc import Mapping
from dataclasses import dataclass, field
from importlib import import_module
from pathlib import Path
from typing import Any

from ..recorders import run_folder
from ..sim.validation import FAIL, PASS

__all__ = ["PointTask", "run_point", "point_key", "code_version", "verdict_of", "summary_row", "VOLATILE_PREFIXES"]

# Columns that differ between two runs of one point (wall clock, where it ran): the rest of
# a row is a function of the point and the code.
VOLATILE_PREFIXES = ("timing.", "worker")
# Summary sections that are not figures of the run (its inputs, versions, model paths).
_NOT_FIGURES = (
    "parameters",
    "versions",
    "plant",
    "summary_version",
    "scenario",
    "controller",
    "index",
    "ended",
    "valid",
    "invalid_reason",
    "failed",
    "stopped_at",
    "validation",
    "verdict",
)


@functools.cache
def code_version() -> str:
    """sha256 (12 hex) of the mjspace sources and the MJCF files, read once per process (the code
    this process runs, not whatever is on disk when a later point arrives)."""
    pkg = Path(__file__).resolve().parent.parent  # mjspace/
    files = sorted(pkg.rglob("*.py")) + sorted(pkg.rglob("*.toml")) + sorted(pkg.rglob("*.xml"))
    h = hashlib.sha256()
    for f in files:
        try:
            h.update(str(f.relative_to(pkg.parent)).encode() + b"\0" + f.read_bytes())
        except OSError:
            pass
    return h.hexdigest()[:12]


def _model_files_hash(model_path: str | None) -> str:
    """Hash of the MJCF files beside the model the point runs on ('' for the packaged default)."""
    if model_path is None:
        return ""
    h = hashlib.sha256()
    for f in sorted(Path(model_path).resolve().parent.glob("*.xml")):
        h.update(f.name.encode() + b"\0" + f.read_bytes())
    return h.hexdigest()[:12]


def point_key(scenario_toml: str, code: str, repeat: int, model_path: str | None = None, copy: int = 0) -> str:
    """The point's identity (16 hex): resolved scenario, code version, model files, repeat index,
    and `copy`: how many earlier points of the sweep resolved to the same scenario (random
    draws can repeat a value; each such point is run and kept, as a repeat is)."""
    h = hashlib.sha256()
    for part in (code, scenario_toml, _model_files_hash(model_path), f"repeat={repeat}", f"copy={copy}"):
        h.update(part.encode() + b"\0")
    return h.hexdigest()[:16]


def verdict_of(summary: Mapping | None) -> tuple[str, list[str]]:
    """A run's verdict word (PASS or FAIL, the word `mjspace run` and `validate` print) and what
    failed, read from its summary.json content.

    The one place the sweep reads a verdict, so that a change of the summary's verdict
    fields changes every table and report the same way. PASS only if the run completed,
    its welds held, no fault occurred and every validation check passed.
    """
    if not summary:
        return FAIL, ["no summary"]
    if summary.get("ended") == "error":
        return FAIL, [str(x) for x in summary.get("failed") or []] or ["error"]
    if "verdict" in summary:  # the summary's own word and what failed
        return (PASS if summary["verdict"] == PASS else FAIL), [str(x) for x in summary.get("failed") or []]
    # older summaries (before the verdict fields): the same rule from valid and the checks
    failed: list[str] = []
    if summary.get("ended") != "completed":
        failed.append(f"ended: {summary.get('ended')}")
    if not summary.get("valid") and not failed:
        failed.append(f"invalid: {summary.get('invalid_reason')}")
    failed += [str(c.get("name")) for c in (summary.get("validation") or {}).get("checks") or [] if not c.get("passed")]
    return (PASS if not failed else FAIL), failed


def _flatten(d: Mapping, prefix: str, out: dict[str, Any]) -> None:
    for k, v in d.items():
        name = f"{prefix}{k}"
        if isinstance(v, Mapping):
            _flatten(v, name + ".", out)
        elif v is None or isinstance(v, (bool, int, float, str)):
            out[name] = v


def summary_row(summary: Mapping | None) -> dict[str, Any]:
    """The summary's figures as flat columns ('tracking.position_m.max', ...), plus the
    validation checks' values and a few derived ratios; inputs and versions left out."""
    row: dict[str, Any] = {}
    if not summary:
        return row
    _flatten({k: v for k, v in summary.items() if k not in _NOT_FIGURES}, "", row)
    for c in (summary.get("validation") or {}).get("checks") or []:
        row[f"validation.{c.get('name')}"] = c.get("value")
    row["validation.passed"] = (summary.get("validation") or {}).get("passed")
    man = summary.get("manipulability") or {}
    for idx in ("mw", "ms"):  # how far the index fell below its start (the population question)
        m = man.get(idx) or {}
        row[f"manipulability.{idx}.min_over_initial"] = (
            (m["min"] / m["initial"]) if m.get("min") is not None and m.get("initial") else None
        )
    plant = summary.get("plant") or {}
    if plant.get("theta0") is not None:
        row["theta0_norm"] = float(sum(x * x for x in plant["theta0"]) ** 0.5)  # [rad] the starting grasp
    row["grasp_residual"] = plant.get("grasp_residual")
    return row


@dataclass(frozen=True)
class PointTask:
    """What a worker needs to run one point (plain data: it crosses process and machine borders)."""

    key: str
    run_dir: str  # the run folder, relative to out_root (a sweep: runs/<key>)
    index: int
    repeat: int
    values: dict[str, Any]
    scenario_toml: str  # the resolved scenario, every field explicit
    out_root: str  # the folder the run folder is relative to (a sweep: its --out)
    logs: bool = True  # write run.mcap and run.rrd
    model_path: str | None = None  # None: the packaged MJCF
    code: str = ""  # the driver's code version; a worker with other code refuses the point
    post: str | None = None  # "module:function" called in the worker as f(task, outcome, error, wall_s)
    meta: dict[str, Any] = field(default_factory=dict)  # carried to `post` (the paper's run spec)


def _call_post(task: PointTask, outcome, error: str | None, wall: float) -> str | None:
    if not task.post:
        return None
    try:
        mod, fn = task.post.split(":")
        getattr(import_module(mod), fn)(task, outcome, error, wall)
        return None
    except Exception:  # noqa: BLE001 - the hook's failure is the point's error, not the worker's
        return traceback.format_exc()


def scenario_method(scenario_toml: str) -> str | None:
    """The controller method named in a scenario TOML text (None if it cannot be read)."""
    import tomllib

    try:
        return tomllib.loads(scenario_toml)["controller"]["method"]
    except (tomllib.TOMLDecodeError, KeyError, TypeError):
        return None


def run_point(task: PointTask) -> dict[str, Any]:
    """Run `task` into <out_root>/<run_dir>/ and return its row. Never raises: a run that
    faults is a row with its cause; one that raises is a row with outcome 'error'; one
    interrupted (SIGTERM, Ctrl-C) has outcome 'interrupted' and is run again on resume."""
    import tomllib

    from ..scenario.toml_io import scenario_from_dict
    from ..sim.plant import DEFAULT_MODEL
    from ..sim.runner import execute

    t0 = time.perf_counter()
    out_dir = Path(task.out_root) / task.run_dir
    if out_dir.exists():  # what an interrupted attempt left behind
        shutil.rmtree(out_dir)
    summary, outcome, error, cause = None, None, None, None
    try:
        here = code_version()
        if task.code and here != task.code:
            raise RuntimeError(
                f"code version mismatch: this worker runs {here}, the sweep {task.code} "
                "(install the same mjspace on every node)"
            )
        sc = scenario_from_dict(tomllib.loads(task.scenario_toml), source=f"point {task.index}")
        outcome = execute(
            sc, out_dir, mcap=task.logs, rerun=task.logs, progress=False, model_path=task.model_path or DEFAULT_MODEL
        )
        summary = outcome.summary
    except KeyboardInterrupt:
        summary = {"ended": "interrupted"}
    except BaseException as exc:  # noqa: BLE001 - a failed point is a row
        error = traceback.format_exc()
        cause = f"{type(exc).__name__}: {exc}"
        sp = out_dir / run_folder.SUMMARY
        summary = json.loads(sp.read_text()) if sp.exists() else None
    wall = time.perf_counter() - t0
    post_error = _call_post(task, outcome, error, wall)
    if post_error and error is None:
        error, cause = post_error, "post-processing: " + post_error.strip().splitlines()[-1]
    if error:
        out_dir.mkdir(parents=True, exist_ok=True)
        (out_dir / "error.txt").write_text(error)
    ended = (summary or {}).get("ended")
    outcome_word = "error" if error else (ended or "error")
    verdict, failed = verdict_of(summary) if not error else (FAIL, [cause or "error"])
    if cause is None and summary and summary.get("stopped_at"):
        cause = summary["stopped_at"].get("cause")
    if cause is None and verdict != PASS:
        cause = "; ".join(failed)
    row: dict[str, Any] = {
        "key": task.key,
        "point": task.index,
        "repeat": task.repeat,
        "controller": scenario_method(task.scenario_toml),
    }
    row.update({f: v for f, v in task.values.items()})
    row.update({"outcome": outcome_word, "verdict": verdict, "failed_checks": failed, "cause": cause})
    row.update(summary_row(summary))
    row.update(
        {
            "code_version": task.code or code_version(),
            "run_dir": task.run_dir,
            "timing.point_wall_s": wall,
            "timing.finished_unix": time.time(),
            "worker": f"{socket.gethostname()}:{os.getpid()}",
            "worker_node": _ray_node_id(),
        }
    )
    return row


def _ray_node_id() -> str:
    """The Ray node this point ran on ("" off Ray): on a cluster the hostname alone cannot tell
    two nodes of one machine apart, and a study wants to know which node produced which row."""
    ray = sys.modules.get("ray")  # imported by the Ray worker that runs this call, never here
    if ray is None or not ray.is_initialized():
        return ""
    return str(ray.get_runtime_context().get_node_id())
