"""The paper's experiments as a list of runs, and the code that runs them (report.py writes the report).

Everything here produces data; nothing here draws or judges. A reproduction is

- the Fig. 3 sweep (analytical model only, :func:`stretch_sweep`): m^w and m^s as the
  target moves along +x from 1.5 m to the reach limit;
- a list of closed-loop runs (:func:`plan`), each a :class:`RunSpec`: a packaged scenario,
  dotted-key overrides, a "reading" of what the paper leaves open, and the starting grasp;
- :func:`run_all`, which runs them as the points of one sweep (:mod:`mjspace.sweep`: its
  process pool, its Parquet table, its resume) with the Fig. 3 sweep beside them. Each run
  writes its own folder (summary.json, timeseries.npz, scenario.toml, and report_extra.json
  with the quantities the report needs that the summary does not carry, computed in the
  worker by :func:`paper_post`).

A run that faults, tears its welds or raises still yields a record: the report says what
failed instead of silently leaving it out.
"""

from __future__ import annotations

import json
import traceback
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..recorders import run_folder
from ..scenario.settings import Scenario
from ..sim.progress import progress_bar
from ..sim.runner import RunOutcome
from ..sim.validation import FAIL, PASS
from ..sweep.executors import Executor
from ..sweep.point import PointTask
from ..sweep.spec import SweepPoint
from .diagnostics import SEARCH_TIMES, min_max_rate, run_extras
from .readings import (
    KINEMATIC,
    READINGS,
    SEARCH_DURATION,
    SEARCH_GRADIENTS,
    SENSITIVITY,
    Reading,
    Sensitivity,
)
from .schedule import expected_wall_s
from .stretch import stretch_sweep

__all__ = [
    "RunSpec",
    "Reading",
    "READINGS",
    "PAPER_ALPHAS",
    "QUICK_ALPHAS",
    "plan",
    "run_spec",
    "run_all",
    "KINEMATIC",
    "Sensitivity",
    "SENSITIVITY",
    "SEARCH_GRADIENTS",
    "SEARCH_TIMES",
    "search_specs",
    "stretch_sweep",
    "min_max_rate",
    "load_trace",
    "load_record",
    "paper_post",
]

# --------------------------------------------------------------------------------------
# what to run
# --------------------------------------------------------------------------------------

PAPER_ALPHAS = (0.0, 10.0, 20.0, 35.0, 50.0)  # Fig. 5 sweep on the circle (35: the paper's choice)
QUICK_ALPHAS = (0.0, 35.0, 50.0)
FULL_DURATIONS = {"self_motion": 10.0, "circle": 10.0, "sine": 12.0}  # one period each (Sec. 4: circle 10 s, sine 12 s)
QUICK_DURATIONS = {"self_motion": 2.0, "circle": 2.0, "sine": 2.0}
METHODS = ("pi", "gp", "qp")


@dataclass(frozen=True)
class RunSpec:
    key: str  # unique, also the run's folder name under <out>/runs/
    scenario: str  # packaged scenario name
    overrides: tuple = ()  # ((dotted key, value), ...)
    reading: str = "baseline"
    grasp: str = "min-norm"
    group: str = ""  # "main" | "alpha" | "ablation"

    def override_dict(self) -> dict:
        return dict(self.overrides)


def plan(
    quick: bool = False,
    durations: dict | None = None,
    alphas: tuple[float, ...] | None = None,
    readings: tuple[Reading, ...] = READINGS,
    duration_scale: float = 1.0,
    groups: tuple[str, ...] = ("kinematic", "sensitivity", "search", "extensions"),
) -> list[RunSpec]:
    """The runs of a reproduction, in a stable order.

    Main (baseline reading): self_motion/qp; circle and sine with pi, gp, qp. Fig. 5:
    circle/qp for every alpha (35 is the main circle run). Ablation: for every other
    reading, self_motion/qp and circle, sine with pi and qp (the claims a reading can move).
    `groups` adds: "kinematic", the main runs and the alphas again on the kinematic plant
    (reading "kinematic"); "sensitivity", the circle and sine with pi, gp, qp at each
    SENSITIVITY setting (keys "sens-<setting>-<scenario>-<method>"); "search", the 76.76 %
    search (:func:`search_specs`); "extensions", issue 15's scenarios with and without their
    pieces (:mod:`mjspace.paper.extensions`). `durations` maps scenario name -> seconds (default: one period
    each, or 2 s with `quick`), scaled by `duration_scale`.
    """
    dur = dict(QUICK_DURATIONS if quick else FULL_DURATIONS)
    dur.update(durations or {})
    dur = {k: round(v * duration_scale, 6) for k, v in dur.items()}
    alphas = tuple(QUICK_ALPHAS if quick else PAPER_ALPHAS) if alphas is None else tuple(alphas)
    specs: list[RunSpec] = []

    def add(reading: Reading, scenario: str, method: str, group: str, extra=(), prefix: str = ""):
        over = (("trajectory.duration", dur[scenario]), ("controller.method", method), *reading.overrides, *extra)
        suffix = "".join(f"-{k.split('.')[-1]}={v:g}" for k, v in extra)
        key = f"{prefix or reading.name}-{scenario}-{method}{suffix}"
        specs.append(RunSpec(key, scenario, over, reading.name, reading.grasp, group))

    base = readings[0]
    add(base, "self_motion", "qp", "main")
    for sc in ("circle", "sine"):
        for m in ("pi", "gp", "qp"):
            add(base, sc, m, "main")
    for a in alphas:
        if a != 35.0:  # the packaged circle alpha: that run is the main circle/qp run
            add(base, "circle", "qp", "alpha", (("controller.alpha", float(a)),))
    for r in readings[1:]:
        add(r, "self_motion", "qp", "ablation")
        for sc in ("circle", "sine"):
            for m in ("pi", "qp"):
                add(r, sc, m, "ablation")
    if "kinematic" in groups:  # the same claims in the paper's kind of simulation: main runs and alphas
        add(KINEMATIC, "self_motion", "qp", "kinematic")
        for sc in ("circle", "sine"):
            for m in METHODS:
                add(KINEMATIC, sc, m, "kinematic")
        for a in alphas:
            if a != 35.0:
                add(KINEMATIC, "circle", "qp", "kinematic", (("controller.alpha", float(a)),))
    if "sensitivity" in groups:  # the circle/sine ranking at other servo bandwidths and rate limits
        for sv in SENSITIVITY:
            r = Reading(base.name, sv.label, (*base.overrides, *sv.overrides), base.grasp)
            for sc in ("circle", "sine"):
                for m in METHODS if sv.affects_pi else ("gp", "qp"):
                    add(r, sc, m, "sensitivity", prefix=f"sens-{sv.name}")
    if "search" in groups:
        specs += search_specs(quick, duration_scale)
    if "extensions" in groups:  # issue 15's scenarios with and without their pieces
        from .extensions import extension_specs

        specs += extension_specs(quick, duration_scale)
    return specs


_SEARCH_READINGS = tuple(r for r in READINGS if r.name != "baseline")


def search_specs(quick: bool = False, duration_scale: float = 1.0) -> list[RunSpec]:
    """The 76.76 % search: self-motion on the kinematic plant under every combination of the
    ablation's readings (key "search-<readings joined by +, or baseline>-<log|raw><alpha>").
    Quick mode: the single readings with grad log m^w, alpha 30."""
    import itertools

    dur = round(SEARCH_DURATION[quick] * duration_scale, 6)
    combos = [()] + [
        c for k in range(1, len(_SEARCH_READINGS) + 1) for c in itertools.combinations(_SEARCH_READINGS, k)
    ]
    specs = []
    for combo in combos:
        if quick and len(combo) > 1:
            continue
        for grad, alpha in SEARCH_GRADIENTS:
            if (len(combo) > 1 or quick) and (grad, alpha) != SEARCH_GRADIENTS[0]:
                continue  # combinations: the default gradient only
            over = [
                ("trajectory.duration", dur),
                ("controller.method", "qp"),
                ("plant.kind", "kinematic"),
                ("controller.alpha", alpha),
                ("controller.normalize_gradient", grad == "log"),
            ]
            grasp = "min-norm"
            for r in combo:
                over += list(r.overrides)
                grasp = r.grasp if r.grasp != "min-norm" else grasp
            name = "+".join(r.name for r in combo) or "baseline"
            specs.append(RunSpec(f"search-{name}-{grad}{alpha:g}", "self_motion", tuple(over), name, grasp, "search"))
    return specs


# --------------------------------------------------------------------------------------
# starting grasps
# --------------------------------------------------------------------------------------

# --------------------------------------------------------------------------------------
# one run (in a worker process)
# --------------------------------------------------------------------------------------


def _scenario_of(spec: RunSpec) -> Scenario:
    from ..scenario.toml_io import load_scenario, with_overrides

    over = spec.override_dict()
    # The starting grasp: each arm's second local minimum of the norm (model.grasp_branch = 1).
    if spec.grasp == "second":
        over["model.grasp_branch"] = 1
    return with_overrides(load_scenario(spec.scenario), **over)


def _point(spec: RunSpec, index: int):
    """The sweep point of a spec."""
    sc = _scenario_of(spec)
    over = spec.override_dict()
    if spec.grasp == "second":
        over["model.grasp_branch"] = 1
    return SweepPoint(index=index, repeat=0, values=over, scenario=sc)


def _record_of(
    spec: RunSpec, out_dir: Path, summary: dict | None, error: str | None, wall: float | None, extra: dict | None = None
) -> dict:
    return {
        "key": spec.key,
        "spec": asdict(spec),
        "out_dir": str(out_dir),
        "summary": summary,
        "extra": extra or {},
        "wall_s": wall,
        "error": error,
    }


def paper_post(task: PointTask, outcome: RunOutcome | None, error: str | None, wall: float) -> None:
    """The sweep's post-run hook for the paper's points (runs in the worker, beside the run):
    report_extra.json (the record without the summary: spec, wall time, traceback, and the
    trace-derived quantities of :func:`_extra`) and report_extra.npz."""
    meta: dict[str, Any] = dict(task.meta["spec"])
    meta["overrides"] = tuple(tuple(x) for x in meta.get("overrides", ()))
    spec = RunSpec(**meta)
    out_dir = Path(task.out_root) / task.run_dir
    out_dir.mkdir(parents=True, exist_ok=True)
    rec = _record_of(spec, out_dir, None, error if outcome is None or error else None, wall)
    if outcome is not None and outcome.result is not None:
        extra = run_extras(outcome.sim, outcome.result.trace.rows, outcome.summary)
        extra["grasp_source"] = "min-norm" if spec.grasp != "second" else "model.grasp_branch = 1"
        np.savez_compressed(
            out_dir / "report_extra.npz",
            base_twist_ctrl=extra.pop("_pred"),
            feas_time=extra.pop("_feas_t"),
            feas_rate=extra.pop("_feas_rate"),
        )
        rec["extra"] = extra
    _write_record(rec, out_dir)


def run_spec(spec: RunSpec, root: str | Path, model_path: str | Path | None = None) -> dict:
    """Run one spec into root/<key>/ in this process and return its record (never raises).

    Record: key, spec (dict), out_dir, summary (the run's summary.json content, or a
    stand-in with ended = "error" when the run could not start), extra (report_extra.json:
    controller-model base-twist error, the index's trend at the end, relaxed fractions),
    wall_s (the run's wall time, setup included), error (traceback or None).
    `model_path`: the MJCF scene (default: the package's mjcf/scene.xml).
    """
    from ..sweep import InlineExecutor

    records, _, _ = run_all([spec], root, jobs=1, sweep=False, model_path=model_path, executor=InlineExecutor())
    return records[spec.key]


def load_trace(out_dir: str | Path) -> dict | None:
    """timeseries.npz (+ report_extra.npz) of a run folder as a dict, or None if there is none."""
    out_dir = Path(out_dir)
    ts = out_dir / run_folder.TIMESERIES
    if not ts.exists():
        return None
    with np.load(ts) as d:
        rows = {k: d[k] for k in d.files}
    ex = out_dir / "report_extra.npz"
    if ex.exists():
        with np.load(ex) as d:
            rows.update({k: d[k] for k in d.files})
    return rows


# --------------------------------------------------------------------------------------
# everything, in parallel
# --------------------------------------------------------------------------------------


def _sweep_job(quick: bool) -> dict:
    try:
        return {"ok": True, "data": stretch_sweep(quick)}
    except BaseException:  # noqa: BLE001
        return {"ok": False, "error": traceback.format_exc()}


def run_all(
    specs: list[RunSpec],
    root: str | Path,
    jobs: int = 2,
    quick: bool = False,
    sweep: bool = True,
    log: Callable[[str], None] | None = None,
    model_path: str | Path | None = None,
    executor: Executor | None = None,
) -> tuple[dict, dict | None, bool]:
    """Run the Fig. 3 sweep and every spec as points of one sweep (mjspace.sweep) over `jobs`
    processes (1: in this process), longest first; root/<key>/ holds each run, root/results.parquet
    their table. A spec whose run folder already has a final row for the same code is not run again.

    Returns ({key: record}, sweep result {"ok", "data"|"error"} or None, interrupted). On
    Ctrl-C or SIGTERM the runs in flight are stopped and recorded as not run; what finished
    is kept, and interrupted is True.
    """
    root = Path(root)
    root.mkdir(parents=True, exist_ok=True)
    # a bar over finished runs (on a terminal, when the caller logs); each log line is one finished run
    bar = progress_bar(len(specs) + int(sweep), "paper", "run", enabled=log is not None)
    say = log or (lambda msg: None)

    def tell(msg: str) -> None:
        if bar.disable:
            say(msg)
        else:
            bar.write(msg)

    def done(msg: str) -> None:
        bar.update(1)
        tell(msg)

    try:
        return _run_points(specs, root, jobs, quick, sweep, done, tell, model_path, executor)
    finally:
        bar.close()


def _run_points(
    specs: list[RunSpec],
    root: Path,
    jobs: int,
    quick: bool,
    sweep: bool,
    done: Callable[[str], None],
    tell: Callable[[str], None],
    model_path: str | Path | None,
    executor: Executor | None,
) -> tuple[dict, dict | None, bool]:
    """run_all's work: `done(line)` once per finished run (and for Fig. 3), `tell(line)` for the rest."""
    from ..errors import ConfigError
    from ..sweep import InlineExecutor, LocalPool, run_points, tasks_for

    records: dict = {}
    points: list[SweepPoint] = []
    by_index: dict[int, RunSpec] = {}
    for s in specs:
        try:
            points.append(_point(s, len(points)))
            by_index[points[-1].index] = s
        except ConfigError as exc:  # a spec that names no valid scenario is a record, not a crash
            records[s.key] = _unplannable(s, root, exc)
            done(f"{s.key:<40} {'error':<10} {FAIL} (ConfigError: {exc})")
    mp = str(model_path) if model_path is not None else None
    tasks = tasks_for(
        points,
        root,
        logs=False,
        model_path=mp,
        run_dirs=lambda p, key: by_index[p.index].key,
        post=f"{paper_post.__module__}:{paper_post.__name__}",
        meta=lambda p: {"spec": asdict(by_index[p.index])},
    )
    scenario_of = {p.index: p.scenario for p in points}
    order = sorted(tasks, key=lambda t: -expected_wall_s(scenario_of[t.index]))  # longest first (schedule.py)
    ex = executor or (InlineExecutor() if jobs <= 1 else LocalPool(jobs))
    res = run_points(
        order,
        root,
        ex,
        side_jobs={"fig3": (_sweep_job, quick)} if sweep else None,
        log=tell,
        on_row=lambda row: done(_line(by_index[row["point"]], row)),
    )
    for t in tasks:
        s = by_index[t.index]
        rec = load_record(root / s.key)
        if rec is None:
            rec = _dead(s, root, "not run: interrupted" if res.interrupted else "not run")
        records[s.key] = rec
    sweep_res = res.side.get("fig3") if sweep else None
    if sweep:
        done(
            "fig3 sweep "
            + ("done" if (sweep_res or {}).get("ok") else "not run (interrupted)" if sweep_res is None else "FAILED")
        )
    return {s.key: records[s.key] for s in specs if s.key in records}, sweep_res, res.interrupted


def _unplannable(spec: RunSpec, root: Path, exc: Exception) -> dict:
    """The record (and report_extra.json) of a spec whose scenario does not validate."""
    summary = {
        "scenario": spec.scenario,
        "controller": spec.override_dict().get("controller.method"),
        "ended": "error",
        "verdict": FAIL,
        "failed": [f"ConfigError: {exc}"],
        "parameters": None,
    }
    rec = _record_of(spec, root / spec.key, summary, traceback.format_exc(), 0.0)
    (root / spec.key).mkdir(parents=True, exist_ok=True)
    _write_record(rec, root / spec.key)
    return rec


def _write_record(rec: dict, out_dir: Path) -> None:
    """report_extra.json: the record without the summary (which is summary.json)."""
    (out_dir / "report_extra.json").write_text(
        json.dumps({k: v for k, v in rec.items() if k != "summary"}, indent=2, default=str) + "\n"
    )


def load_record(run_dir: str | Path) -> dict | None:
    """A run's record from its folder (report_extra.json + summary.json), None if it never ran."""
    d = Path(run_dir)
    ex = d / "report_extra.json"
    if not ex.exists():
        return None
    rec = json.loads(ex.read_text())
    rec["out_dir"] = str(d)
    sp = d / run_folder.SUMMARY
    spec = rec.get("spec") or {}
    rec["summary"] = (
        json.loads(sp.read_text())
        if sp.exists()
        else {
            "scenario": spec.get("scenario"),
            "controller": dict(spec.get("overrides") or ()).get("controller.method"),
            "ended": "error",
            "verdict": FAIL,
            "failed": [(rec.get("error") or "no summary.json").strip().splitlines()[-1]],
        }
    )
    return rec


def _dead(s: RunSpec, root: Path, why: str) -> dict:
    return {
        "key": s.key,
        "spec": asdict(s),
        "out_dir": str(Path(root) / s.key),
        "extra": {},
        "wall_s": None,
        "error": why,
        "summary": {
            "scenario": s.scenario,
            "controller": s.override_dict().get("controller.method"),
            "ended": "error",
            "verdict": FAIL,
            "failed": [why],
        },
    }


def _line(spec: RunSpec, row: dict) -> str:
    w = row.get("timing.point_wall_s")
    return (
        f"{spec.key:<40} {row.get('outcome', '?'):<10} {row.get('verdict')}"
        + (f" ({row.get('cause')})" if row.get("verdict") != PASS and row.get("cause") else "")
        + (f"  {w:.1f} s" if w is not None else "")
    )
