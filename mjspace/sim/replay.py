"""Validation from the log: ``mjspace validate RUN_DIR`` recomputes every figure from the logged states.

For each log in the folder (``timeseries.npz``, ``run.mcap``), every logged step's MuJoCo
``qpos``/``qvel`` is put into a plant built from the MJCF attached to the log (itself
checked against the analytical model first), and :class:`mjspace.judge.Judge` recomputes
P and L with MuJoCo and with the analytical model, the predicted base twist and the weld
violation; :func:`mjspace.validation.validate_trace` holds them against the budgets. Then:

- the figures stored in each log must equal the recomputed ones (to round-off), and the
  check values in ``summary.json`` must equal the recomputed checks: a stored figure that
  was edited, or a state that was, is a FAIL that says which, where and by how much;
- the two logs must hold the same states;
- a completed run must hold every step of its scenario.

A folder with only ``run.mcap`` is validated from it; when its writer was killed, what was
flushed is validated and the result says up to which time (the verdict is FAIL: the run did
not complete). A missing, corrupt or truncated file is a LogError naming it (exit 2).
"""

from __future__ import annotations

import math
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..control.clearance import CLEARANCE_RANGE, Clearance, obstacles_of
from ..control.pieces.joint_limits import range_margin
from ..control.task import joint_range
from ..errors import ConfigError, LogError
from ..model.kinematics import ChainModel
from ..robot.description import packaged_robot
from ..scenario.settings import Scenario
from .factory import with_joint_range, with_target
from .judge import FIGURE_KEYS, Judge
from .logread import (
    MCAP_NAME,
    MJCF_ATTACHMENT,
    NPZ_NAME,
    SCENARIO_NAME,
    SUMMARY_NAME,
    McapLog,
    read_mcap,
    read_npz,
    read_summary,
)
from .mjcf_reader import load_robot
from .modelcheck import check_plant
from .plant import Plant
from .validation import Budgets, Check, format_checks, validate_trace, verdict

__all__ = ["RunValidation", "SourceResult", "validate_run", "STORED_RTOL", "STORED_ATOL"]

# A stored figure "agrees" with its recomputation within round-off: |a - b| <= ATOL + RTOL |b|.
STORED_RTOL, STORED_ATOL = 1e-9, 1e-15
STATE_ATOL = 1e-12  # npz and MCAP states must agree to this [m, rad, m/s, rad/s]
LIMIT_KEYS = ("clearance_min", "joint_range_margin")  # issue 15's figures, recomputed like the judge's


@dataclass
class SourceResult:
    """One log replayed: how far it goes, its checks, and where its stored figures disagree."""

    name: str
    steps: int
    t_end: float
    complete: bool
    checks: list[Check]
    tampered: list[str] = field(default_factory=list)


@dataclass
class RunValidation:
    run_dir: Path
    ended: str
    sources: list[SourceResult]
    verdict: str
    failed: list[str]
    notes: list[str]

    @property
    def checks(self) -> list[Check]:
        return self.sources[0].checks

    @property
    def passed(self) -> bool:
        return self.verdict == "PASS"

    def to_dict(self) -> dict:
        return {
            "source": str(self.run_dir),
            "verdict": self.verdict,
            "passed": self.passed,
            "ended": self.ended,
            "failed": self.failed,
            "notes": self.notes,
            "checks": [c.to_dict() for c in self.checks],
            "logs": [
                {
                    "name": s.name,
                    "steps": s.steps,
                    "t_end": s.t_end,
                    "complete": s.complete,
                    "checks": [c.to_dict() for c in s.checks],
                    "tampered": s.tampered,
                }
                for s in self.sources
            ],
        }

    def format(self) -> str:
        lines = [f"validation of {self.run_dir} (ended: {self.ended})"]
        for s in self.sources:
            lines.append(
                f"{s.name}: {s.steps} steps replayed, t = 0 .. {s.t_end:.3f} s"
                + ("" if s.complete else " (log incomplete: validated up to there)")
            )
        lines.append(
            f"recomputed from the logged qpos/qvel with MuJoCo and the analytical model ({self.sources[0].name}):"
        )
        lines.append(format_checks(self.checks))
        lines += [f"note: {n}" for n in self.notes]
        lines.append(f"verdict: {self.verdict}")
        lines += [f"  failed: {f}" for f in self.failed]
        return "\n".join(lines)


def _agree(a, b) -> tuple[bool, float, int]:
    """Do stored `a` and recomputed `b` agree per step? (ok, worst difference, its step index)."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    if a.shape != b.shape:
        return False, math.inf, -1
    with np.errstate(invalid="ignore"):  # equal infinities (a robot without joint ranges) differ by 0
        diff = np.where(a == b, 0.0, np.abs(a - b)).reshape(len(a), -1) if len(a) else np.zeros((0, 1))
    tol = STORED_ATOL + STORED_RTOL * np.abs(b).reshape(len(b), -1)
    bad = (diff > tol) | (np.isnan(a) != np.isnan(b)).reshape(diff.shape)
    if not bad.any():
        return True, float(np.nanmax(diff)) if diff.size else 0.0, -1
    i = int(np.flatnonzero(bad.any(axis=1))[0])
    return False, float(np.nanmax(diff[i])) if np.isfinite(diff[i]).any() else math.nan, i


def _plant(xml: str, source: str, sc: Scenario) -> Plant:
    """A plant on the logged MJCF text with the scenario's [target], checked against the scenario's
    robot (one robot per run): a packaged robot's data, or the robot read from that text when the
    scenario names its own MJCF."""
    with tempfile.TemporaryDirectory() as tmp:
        f = Path(tmp) / MJCF_ATTACHMENT
        f.write_text(xml)
        robot = packaged_robot(sc.robot.name) if sc.robot.mjcf is None else load_robot(mjcf=f)[0]
        held = with_target(robot, sc.target)
        plant = Plant(held, f, set_target=held is not robot, obstacles=obstacles_of(sc.obstacle))
        plant.model_path = Path(source)  # name the log in messages, not the temporary file
    check_plant(plant, held)
    return plant


def _replay(
    plant: Plant,
    judge: Judge,
    time: np.ndarray,
    qpos: np.ndarray,
    qvel: np.ndarray,
    limits: tuple[Clearance, tuple[np.ndarray, np.ndarray]] | None = None,
) -> dict:
    m = plant.model
    if qpos.ndim != 2 or qpos.shape[1] != m.nq or qvel.shape != (len(qpos), m.nv):
        raise LogError(
            f"the logged states have shape qpos {qpos.shape}, qvel {qvel.shape}; the attached MJCF has "
            f"nq = {m.nq}, nv = {m.nv}"
        )
    rows: dict[str, list] = {"time": list(time), "base_twist": []}
    for k in FIGURE_KEYS + (LIMIT_KEYS if limits is not None else ()):
        rows[k] = []
    for i in range(len(qpos)):
        Judge.load_state(plant, qpos[i], qvel[i], float(time[i]))
        fig = judge.figures(plant)
        st = plant.state()
        rows["base_twist"].append(st.base_twist)
        for k in FIGURE_KEYS:
            rows[k].append(getattr(fig, k))
        if limits is not None:  # issue 15's figures, as the loop computes them (sim.loop)
            geometry, (lo, hi) = limits
            if i == 0:
                geometry.set_qpos(qpos[0])
                geometry.choose_pairs()
            geometry.set_qpos(qpos[i])
            d = geometry.distances(CLEARANCE_RANGE)
            rows["clearance_min"].append(float(d.min()) if d.size else CLEARANCE_RANGE)
            rows["joint_range_margin"].append(float(np.min(range_margin(st.theta, lo, hi))))
    return {k: np.asarray(v, dtype=float) for k, v in rows.items()}


def _tampering(name: str, rows: dict, stored: dict, steps: np.ndarray) -> list[str]:
    out = []
    for k in FIGURE_KEYS + LIMIT_KEYS:
        if k not in rows:
            continue
        if k not in stored:
            continue
        ok, worst, i = _agree(stored[k], rows[k])
        if not ok:
            at = f"step {int(steps[i])}" if i >= 0 else f"shape {np.shape(stored[k])} vs {np.shape(rows[k])}"
            out.append(
                f"{name}: stored {k} differs from the one recomputed from its logged state at {at} "
                f"(by {worst:.3e}): the log was changed after the run"
            )
    return out


def _mcap_stored(log: McapLog, steps: np.ndarray) -> dict:
    out = {}
    for k in FIGURE_KEYS:
        if all(k in log.stored.get(int(s), {}) for s in steps):
            out[k] = [log.stored[int(s)][k] for s in steps]
    return out


def _scenario(run_dir: Path, log: McapLog | None, summary: dict | None) -> Scenario:
    from ..scenario.toml_io import load_scenario, scenario_from_dict

    f = run_dir / SCENARIO_NAME
    try:
        if f.is_file():
            return load_scenario(f)
        if log is not None and SCENARIO_NAME in log.attachments:
            with tempfile.TemporaryDirectory() as tmp:
                g = Path(tmp) / SCENARIO_NAME
                g.write_bytes(log.attachments[SCENARIO_NAME])
                return load_scenario(g)
        if summary and isinstance(summary.get("parameters"), dict):
            return scenario_from_dict(summary["parameters"])
    except ConfigError as exc:
        raise LogError(f"{run_dir}: the run's scenario cannot be read back ({exc})") from None
    raise LogError(f"{run_dir}: no {SCENARIO_NAME}, and the log has no scenario attached")


@dataclass
class _Logs:
    """The files of a run folder, read back (None: absent)."""

    run_dir: Path
    summary: dict | None
    npz: dict | None
    log: McapLog | None
    notes: list[str]

    @property
    def finished(self) -> bool:
        return self.npz is not None or self.summary is not None  # the runner writes both when the run ends


def _read(path: str | Path) -> _Logs:
    """Locate and read a run folder's files (LogError for a missing folder, a broken or cut file)."""
    p = Path(path)
    if not p.exists():
        raise LogError(f"{p}: no such run folder")
    mcap_path: Path | None
    npz_path: Path | None
    summary_path: Path | None
    if p.is_file():
        if p.suffix != ".mcap":
            raise LogError(f"{p}: not a run folder (give the folder `mjspace run` wrote, or its .mcap file)")
        run_dir, mcap_path, npz_path, summary_path = p.parent, p, None, None
    else:
        run_dir, summary_path = p, p / SUMMARY_NAME
        mcap_path = p / MCAP_NAME if (p / MCAP_NAME).exists() else None
        npz_path = p / NPZ_NAME if (p / NPZ_NAME).exists() else None
    logs = _Logs(
        run_dir,
        read_summary(summary_path) if summary_path else None,
        read_npz(npz_path) if npz_path else None,
        read_mcap(mcap_path) if mcap_path else None,
        [],
    )
    if logs.npz is not None and not {"qpos", "qvel", "time"} <= set(logs.npz):
        if logs.log is None:
            raise LogError(
                f"{npz_path}: holds no logged qpos/qvel (written by an older mjspace?) and there is no "
                f"{MCAP_NAME} to validate from"
            )
        logs.notes.append(f"{NPZ_NAME} holds no qpos/qvel (an older mjspace wrote it): validated from {MCAP_NAME} only")
        logs.npz = None
    if logs.npz is None and logs.log is None:
        listing = ", ".join(sorted(x.name for x in run_dir.iterdir())[:12]) or "nothing"
        raise LogError(f"{run_dir}: holds neither {NPZ_NAME} nor {MCAP_NAME} (it holds: {listing})")
    log = logs.log
    if log is not None and not log.complete and logs.finished:
        last = f"step {log.steps[-1]} (t = {log.time[-1]:.3f} s)" if log.steps else "its first step"
        raise LogError(
            f"{mcap_path}: truncated or corrupt: it ends after {last} without its footer "
            f"({log.problem or 'end of file'}), although the run folder says the run ended"
        )
    return logs


def _attached_mjcf(logs: _Logs) -> tuple[str, str, list[str]]:
    """(source name, MJCF text, failures) of the MJCF attached to the logs."""
    xmls = {}
    if logs.npz is not None and "mjcf_xml" in logs.npz:
        xmls[NPZ_NAME] = str(logs.npz["mjcf_xml"])
    if logs.log is not None and MJCF_ATTACHMENT in logs.log.attachments:
        xmls[MCAP_NAME] = logs.log.attachments[MJCF_ATTACHMENT].decode("utf-8", errors="replace")
    if not xmls:
        raise LogError(
            f"{logs.run_dir}: no MJCF attached to the log ({MJCF_ATTACHMENT} in {MCAP_NAME}, mjcf_xml in "
            f"{NPZ_NAME}): nothing to recompute the momentum with"
        )
    failed = (
        [f"the MJCF attached to {MCAP_NAME} differs from the one in {NPZ_NAME}"] if len(set(xmls.values())) > 1 else []
    )
    name, xml = next(iter(xmls.items()))
    return name, xml, failed


def _replay_sources(
    logs: _Logs,
    plant: Plant,
    judge: Judge,
    budgets: Budgets | None,
    limits: tuple[Clearance, tuple[np.ndarray, np.ndarray]],
    judged: tuple[str, ...],
):
    """Each log replayed: its SourceResult and its states (for the cross-check); `limits`: the
    controller's geometry over the attached MJCF and the run's joint ranges (lower, upper) [rad],
    `judged`: the run's pieces (limit_checks)."""
    sources: list[SourceResult] = []
    states: dict[str, dict] = {}
    if logs.npz is not None:
        npz = logs.npz
        t, qp, qv = (np.asarray(npz[k], float) for k in ("time", "qpos", "qvel"))
        rows = _replay(plant, judge, t, qp, qv, limits)
        steps = np.arange(len(t))
        stored = {k: npz[k] for k in FIGURE_KEYS + LIMIT_KEYS if k in npz}
        t_end = float(t[-1]) if len(t) else math.nan
        checks = validate_trace(rows, budgets, judged)
        sources.append(SourceResult(NPZ_NAME, len(t), t_end, True, checks, _tampering(NPZ_NAME, rows, stored, steps)))
        states[NPZ_NAME] = {"step": steps, "qpos": qp, "qvel": qv, "time": t}
    if logs.log is not None:
        log, a = logs.log, logs.log.arrays()
        rows = _replay(plant, judge, a["time"], a["qpos"], a["qvel"], limits)
        t_end = float(a["time"][-1]) if len(a["time"]) else math.nan
        tampered = _tampering(MCAP_NAME, rows, _mcap_stored(log, a["step"]), a["step"])
        checks = validate_trace(rows, budgets, judged)
        sources.append(SourceResult(MCAP_NAME, len(a["time"]), t_end, log.complete, checks, tampered))
        states[MCAP_NAME] = a
        if not log.complete:
            logs.notes.append(
                f"{MCAP_NAME} ends without its footer (the writer was stopped): validated the "
                f"{len(a['time'])} steps flushed, up to t = {t_end:.3f} s"
            )
    return sources, states


def validate_run(path: str | Path, budgets: Budgets | None = None) -> RunValidation:
    """Validate a run folder (or a lone .mcap file) from its logged states (see the module docstring)."""
    logs = _read(path)
    src_name, xml, failed_extra = _attached_mjcf(logs)
    summary = logs.summary
    sc = _scenario(logs.run_dir, logs.log, summary)
    plant = _plant(xml, f"the MJCF attached to {logs.run_dir / src_name}", sc)
    if sc.plant.kind == "kinematic" and logs.npz is not None and "integration_error" in logs.npz:
        return _validate_kinematic(logs, summary)
    judge = Judge(ChainModel(plant.robot), controller_has_target=sc.model.include_target)
    robot = with_joint_range(plant.robot, sc.robot.joint_lower, sc.robot.joint_upper)
    limits = (Clearance(ChainModel(robot), "", obstacles_of(sc.obstacle), xml=xml), joint_range(ChainModel(robot)))
    sources, states = _replay_sources(logs, plant, judge, budgets, limits, tuple(sc.controller.pieces))
    if len(states) == 2:
        failed_extra += _cross_check(states[NPZ_NAME], states[MCAP_NAME], logs.log.complete if logs.log else True)
    ended = summary.get("ended", "unknown") if summary else "incomplete"
    if summary is None and logs.finished:
        logs.notes.append(f"no {SUMMARY_NAME}: the run's end is unknown")
    n_expected = int(round(sc.trajectory.duration / sc.controller.control_period)) + 1
    if ended == "completed" and sources[0].steps != n_expected:
        failed_extra.append(
            f"the run says it completed, but {sources[0].name} holds {sources[0].steps} steps of "
            f"the scenario's {n_expected}"
        )
    if summary is not None:
        failed_extra += _summary_check(summary, sources[0].checks)
    weld = sources[0].checks
    torn = any(c.key == "weld_pos" and not (c.value <= sc.plant.weld_tear_pos) for c in weld) or any(
        c.key == "weld_rot" and not (c.value <= sc.plant.weld_tear_rot) for c in weld
    )
    stop = (summary or {}).get("stopped_at") or {}
    fault = stop.get("cause") if ended == "fault" else None
    _word, failed = verdict(ended, torn, fault, sources[0].checks)
    for s in sources[1:]:
        failed += [f"{s.name}: {c.describe()}" for c in s.checks if c.passed is False]
    for s in sources:
        failed += s.tampered
    failed += failed_extra
    return RunValidation(logs.run_dir, ended, sources, "PASS" if not failed else "FAIL", failed, logs.notes)


def _validate_kinematic(logs: _Logs, summary: dict | None) -> RunValidation:
    """A kinematic-plant run: no physics to replay (its momentum is zero by construction, it has no
    welds); the logged step-doubling integration-error estimate is what is judged."""
    npz = logs.npz
    assert npz is not None
    t = np.asarray(npz["time"], float)
    checks = validate_trace({"time": t, "integration_error": np.asarray(npz["integration_error"], float)})
    ended = summary.get("ended", "unknown") if summary else "incomplete"
    stop = (summary or {}).get("stopped_at") or {}
    word, failed = verdict(ended, False, stop.get("cause") if ended == "fault" else None, checks)
    logs.notes.append("kinematic plant: nothing physical to replay; the logged integration-error estimate is judged")
    src = SourceResult(NPZ_NAME, len(t), float(t[-1]) if len(t) else math.nan, True, checks)
    return RunValidation(logs.run_dir, ended, [src], word, failed, logs.notes)


def _cross_check(a: dict, b: dict, b_complete: bool) -> list[str]:
    """The npz and the MCAP must log the same states (the MCAP may stop early only if cut)."""
    n = min(len(a["time"]), len(b["time"]))
    out = []
    if b_complete and len(a["time"]) != len(b["time"]):
        out.append(f"{NPZ_NAME} holds {len(a['time'])} steps, {MCAP_NAME} {len(b['time'])}")
    for k in ("time", "qpos", "qvel"):
        x, y = np.asarray(a[k][:n], float), np.asarray(b[k][:n], float)
        if x.shape != y.shape:
            out.append(f"{NPZ_NAME} and {MCAP_NAME} log {k} of different shapes {x.shape} and {y.shape}")
            continue
        d = np.abs(x - y).reshape(n, -1) if n else np.zeros((0, 1))
        bad = np.flatnonzero((d > STATE_ATOL).any(axis=1) | np.isnan(d).any(axis=1))
        if bad.size:
            i = int(bad[0])
            out.append(
                f"{NPZ_NAME} and {MCAP_NAME} log different {k} at step {i} (by {np.nanmax(d[i]):.3e}): "
                "one of them was changed after the run"
            )
    return out


def _summary_check(summary: dict, checks: list[Check]) -> list[str]:
    """summary.json's check values must be the recomputed ones."""
    stored = (summary.get("validation") or {}).get("checks") or []
    if not isinstance(stored, list):
        return [f"{SUMMARY_NAME}: its validation checks are not a list"]
    by_name = {c.name: c for c in checks}
    out = []
    for s in stored:
        if not isinstance(s, dict) or s.get("name") not in by_name:
            continue
        c = by_name[s["name"]]
        v = s.get("value")
        v = math.nan if v is None else v
        try:
            ok = (math.isnan(v) and math.isnan(c.value)) or abs(float(v) - c.value) <= STORED_ATOL + STORED_RTOL * abs(
                c.value
            )
        except (TypeError, ValueError):
            ok = False
        if not ok:
            out.append(
                f"{SUMMARY_NAME}: {c.name} is stored as {v!r}, recomputed {c.value:.6e}: the summary was "
                "changed after the run"
            )
    return out
