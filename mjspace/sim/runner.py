"""A run as users see it: a folder with summary.json, timeseries.npz, scenario.toml and the logs
(the layout: :mod:`mjspace.recorders.run_folder`).

The runner owns the recorders: it opens them, the loop feeds them, and whatever ends the
run the runner closes every one it opened and writes summary.json; a run that stopped
early says where and why.
"""

from __future__ import annotations

import json
import os
import time
from collections.abc import Callable
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import ConfigError
from ..recorders import run_folder
from ..recorders.record import Recorder, RunContext
from ..scenario.settings import Scenario
from ..scenario.toml_io import scenario_to_dict, scenario_to_toml
from .factory import build_simulation
from .interrupts import sigterm_interrupts
from .loop import Simulation
from .mjcf import ROBOT_FILE, SCENE_FILE
from .summary import build_summary, package_versions
from .validation import FAIL

__all__ = ["execute", "default_run_dir", "prepare_out_dir", "writable_dir", "RunOutcome"]


class RunOutcome:
    def __init__(self, out_dir: Path, summary: dict, result, sim: Simulation):
        self.out_dir = out_dir
        self.summary = summary
        self.result = result
        self.sim = sim


def default_run_dir(scenario: Scenario, root: Path | None = None) -> Path:
    stamp = datetime.now(UTC).strftime("%Y%m%dT%H%M%S%fZ")
    root = Path("runs") if root is None else root
    return root / f"{scenario.name}-{scenario.controller.method}-{stamp}"


def writable_dir(path: Path, flag: str = "--out") -> Path:
    """Create `path` (and its parents) and make sure a file can be written in it, or ConfigError."""
    path = Path(path)
    try:
        path.mkdir(parents=True, exist_ok=True)
        probe = path / ".mjspace-write-test"
        probe.write_bytes(b"")
        probe.unlink()
    except OSError as exc:
        raise ConfigError(
            flag, f"cannot write into {path}: {exc.strerror or exc}", "a folder you can create and write"
        ) from None
    return path


def prepare_out_dir(scenario: Scenario, out_dir: Path | None, overwrite: bool = False) -> Path:
    """The run folder for the CLI: refuses one that already holds a run unless `overwrite`
    (then that run's files are removed first), and checks it can be written."""
    out_dir = default_run_dir(scenario) if out_dir is None else Path(out_dir)
    old = [f for f in run_folder.RUN_FILES if (out_dir / f).exists()] if out_dir.is_dir() else []
    if old and not overwrite:
        raise ConfigError(
            "--out",
            f"{out_dir} already holds a run ({', '.join(old)})",
            "a new folder, or add --overwrite to replace that run",
        )
    for f in old:
        try:
            (out_dir / f).unlink()
        except OSError as exc:
            raise ConfigError(
                "--out", f"cannot remove {out_dir / f}: {exc.strerror or exc}", "a folder you can write"
            ) from None
    # nothing is created before the run starts (a bad scenario leaves no folder): check the
    # nearest existing ancestor instead
    base = out_dir
    while not base.exists() and base != base.parent:
        base = base.parent
    if not base.is_dir() or not os.access(base, os.W_OK | os.X_OK):
        why = "not a folder" if not base.is_dir() else "not writable"
        raise ConfigError("--out", f"cannot write {out_dir}: {base} is {why}", "a folder you can create and write")
    return out_dir


def _recorders(
    mcap: bool, rerun: bool, flush_every: int, live: Any = None, spawn: bool = False, connect: str | None = None
) -> list[Recorder]:
    recs: list[Recorder] = []
    if mcap:
        from ..recorders import McapRecorder

        recs.append(McapRecorder(flush_every=flush_every, live=live))
    if rerun:
        from ..recorders import RerunRecorder

        recs.append(RerunRecorder(spawn=spawn, connect=connect))
    return recs


def _context(scenario: Scenario, sim: Simulation, out_dir: Path, toml: str, sdict: dict) -> RunContext:
    """What the recorders need to open their files: the model, its MJCF text, the scenario, metadata."""
    robot_file = sim.plant.model_path
    if robot_file.name == SCENE_FILE and (robot_file.parent / ROBOT_FILE).is_file():
        robot_file = robot_file.parent / ROBOT_FILE
    meta = {
        "run_name": out_dir.name,
        "scenario": scenario.name,
        "controller": scenario.controller.method,
        "model_hash": sim.plant.model_hash,
        **{f"version.{k}": v for k, v in package_versions().items()},
        "parameters": json.dumps(sdict, sort_keys=True),
    }
    ref_t = np.linspace(0.0, scenario.trajectory.duration, 400)
    ctx = RunContext(
        out_dir=out_dir,
        model=sim.plant.model,
        mjcf_xml=robot_file.read_text(),
        scenario_toml=toml,
        metadata=meta,
        joint_names=sim.robot.joint_names(),
        rate_limit=sim.task.rate_limit,
        # base-frame references are drawn relative to the initial base pose (the origin)
        reference_path=sim.reference.position(ref_t),
    )
    return ctx


def execute(
    scenario: Scenario,
    out_dir: Path | None = None,
    mcap: bool = True,
    rerun: bool = True,
    progress: bool = False,
    model_path: str | Path | None = None,
    flush_every: int = 50,
    setup: Callable[[Simulation], None] | None = None,
    log_every: int = 1,
    live: Any = None,
    spawn: bool = False,
    connect: str | None = None,
    log_thread: bool | None = None,
) -> RunOutcome:
    """Run a scenario into `out_dir` (default: runs/<scenario>-<controller>-<UTC time>/).

    `setup(sim)`, if given, is called after the simulation is built (tests use it to apply
    an external wrench, for example). The logs keep every `log_every`-th control step (and
    the first, last and a faulting one); timeseries.npz and the summary keep every step.
    `live` (a recorders.LiveServer) serves the MCAP's channels to Foxglove while the run goes
    on; `spawn` / `connect` (an address) stream the Rerun log to a viewer. Both files are
    written either way. `log_thread`: Simulation.run's (None: the log worker's thread where
    it is measured to be faster, log_worker.ThreadGate).
    """
    t0 = time.perf_counter()
    sim = build_simulation(scenario, model_path)
    if setup is not None:
        setup(sim)
    setup_time = time.perf_counter() - t0
    out_dir = writable_dir(default_run_dir(scenario) if out_dir is None else Path(out_dir))
    toml = scenario_to_toml(scenario)
    (out_dir / run_folder.SCENARIO).write_text(toml)
    sdict = scenario_to_dict(scenario)
    ctx = _context(scenario, sim, out_dir, toml, sdict)
    recorders = _recorders(mcap, rerun, flush_every, live, spawn, connect)
    opened: list[Recorder] = []  # the runner owns the recorders: opened here, closed below
    summary, result = None, None
    try:
        with sigterm_interrupts():
            for r in recorders:
                r.open(ctx)
                opened.append(r)
            result = sim.run(opened, progress=progress, log_every=log_every, log_thread=log_thread)
        result.trace.save(out_dir / run_folder.TIMESERIES, mjcf_xml=ctx.mjcf_xml)
        summary = build_summary(result, sim, sdict, setup_time)
    except BaseException as exc:
        summary = {
            "scenario": scenario.name,
            "controller": scenario.controller.method,
            "ended": "error",
            "verdict": FAIL,
            "failed": [f"not completed ({type(exc).__name__}: {exc})"],
            "parameters": sdict,
        }
        raise
    finally:
        errors = []
        for r in opened:
            try:
                r.close(summary)
            except Exception as exc:  # a failing sink must not hide the run's own outcome
                errors.append(f"{type(r).__name__}: {exc}")
        if summary is not None:
            if errors:
                summary["recorder_errors"] = errors
            (out_dir / run_folder.SUMMARY).write_text(json.dumps(summary, indent=2, sort_keys=False) + "\n")
    return RunOutcome(out_dir, summary, result, sim)
