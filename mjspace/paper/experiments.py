"""The paper's experiments as a list of runs, and the code that runs them (report.py writes the report).

Everything here produces data; nothing here draws or judges. A reproduction is

- the Fig. 3 sweep (analytical model only, :func:`stretch_sweep`): m^w and m^s as the
  target moves along +x from 1.5 m to the reach limit;
- a list of closed-loop runs (:func:`plan`), each a :class:`RunSpec`: a packaged scenario,
  dotted-key overrides, a "reading" of what the paper leaves open, and the starting grasp;
- :func:`run_all`, which spreads the runs and the sweep over processes. Each run writes
  its own folder (summary.json, timeseries.npz, scenario.toml, and report_extra.json with
  the quantities the report needs that the summary does not carry).

A run that faults, tears its welds or raises still yields a record: the report says what
failed instead of silently leaving it out.
"""

from __future__ import annotations

import json
import os
import time
import traceback
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..recorders import run_folder
from ..scenario.settings import Scenario
from ..sim.progress import progress_bar
from ..sim.validation import FAIL, PASS
from .diagnostics import SEARCH_TIMES, SOURCE_HASH, controller_base_twist, min_max_rate, run_extras, source_hash
from .readings import (
    KINEMATIC,
    READINGS,
    SEARCH_DURATION,
    SEARCH_GRADIENTS,
    SENSITIVITY,
    Reading,
    Sensitivity,
)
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
    "controller_base_twist",
    "min_max_rate",
    "source_hash",
    "SOURCE_HASH",
    "load_trace",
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


def _run_one(spec: RunSpec, sc: Scenario, out_dir: Path, model_path: str | Path | None) -> tuple[dict, dict]:
    """Run `sc` into out_dir (no logs); its summary and report extras (arrays to report_extra.npz)."""
    from ..model.ik import grasp_configuration
    from ..sim.plant import DEFAULT_MODEL
    from ..sim.runner import execute

    grasp_note = {"source": "min-norm" if spec.grasp != "second" else "model.grasp_branch = 1"}

    def setup(sim):
        theta = sim.theta0
        if spec.grasp == "second":
            theta = grasp_configuration(sim.chain, sim.reference.position(0.0), sim.reference.quat_at(0.0))[0]
        grasp_note["min_norm"] = float(np.linalg.norm(theta))

    outcome = execute(
        sc, out_dir, mcap=False, rerun=False, progress=False, setup=setup, model_path=model_path or DEFAULT_MODEL
    )
    extra = run_extras(outcome.sim, outcome.result.trace.rows, outcome.summary)
    extra.update({f"grasp_{k}": v for k, v in grasp_note.items()})
    np.savez_compressed(
        out_dir / "report_extra.npz",
        base_twist_ctrl=extra.pop("_pred"),
        feas_time=extra.pop("_feas_t"),
        feas_rate=extra.pop("_feas_rate"),
    )
    return outcome.summary, extra


def run_spec(spec: RunSpec, root: str | Path, model_path: str | Path | None = None) -> dict:
    """Run one spec into root/<key>/ and return its record (never raises).

    Record: key, spec (dict), out_dir, summary (the run's summary.json content, or a
    stand-in with ended = "error" when the run could not start), extra (report_extra.json:
    controller-model base-twist error, the index's trend at the end, relaxed fractions),
    wall_s (the process's wall time for the whole run, setup included), error (traceback or None).
    `model_path`: the MJCF scene (default: the package's robot/mjcf/scene.xml).
    """
    from ..scenario.toml_io import scenario_to_dict

    t0 = time.perf_counter()
    out_dir = Path(root) / spec.key
    rec: dict[str, Any] = {
        "key": spec.key,
        "spec": asdict(spec),
        "out_dir": str(out_dir),
        "summary": None,
        "extra": {},
        "wall_s": None,
        "error": None,
    }
    sc = None
    try:
        sc = _scenario_of(spec)
        rec["summary"], rec["extra"] = _run_one(spec, sc, out_dir, model_path)
    except BaseException as exc:  # noqa: BLE001 - a failed run is reported, not raised
        rec["error"] = "interrupted" if isinstance(exc, KeyboardInterrupt) else traceback.format_exc()
        summ = out_dir / run_folder.SUMMARY
        if summ.exists():
            rec["summary"] = json.loads(summ.read_text())
        else:
            rec["summary"] = {
                "scenario": spec.scenario,
                "controller": dict(spec.overrides).get("controller.method"),
                "ended": "error",
                "verdict": FAIL,
                "failed": [f"{type(exc).__name__}: {exc}"],
                "parameters": scenario_to_dict(sc) if sc is not None else None,
            }
    rec["wall_s"] = time.perf_counter() - t0
    out_dir.mkdir(parents=True, exist_ok=True)
    (out_dir / "report_extra.json").write_text(
        json.dumps({k: v for k, v in rec.items() if k != "summary"}, indent=2, default=str) + "\n"
    )
    return rec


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

_THREAD_VARS = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")


def _worker_init() -> None:
    """Import the whole pipeline at worker start, so that every run of one reproduction uses the
    code as it was when the pool started (not whatever is on disk when its first task arrives)."""
    from .. import control  # noqa: F401
    from ..sim import loop, runner, summary, validation  # noqa: F401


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
) -> tuple[dict, dict | None, bool]:
    """Run the Fig. 3 sweep and every spec over `jobs` processes (1: in this process).

    Returns ({key: record}, sweep result {"ok", "data"|"error"} or None, interrupted). Each
    worker builds its own Simulation; BLAS is held to one thread per worker so that `jobs`
    processes use `jobs` cores. On Ctrl-C the pending runs are cancelled and recorded as
    not run; what finished is kept, and interrupted is True.
    """
    root = Path(root)
    root.mkdir(parents=True, exist_ok=True)
    # a bar over finished runs (on a terminal, when the caller logs); each log line is one finished run
    bar = progress_bar(len(specs) + int(sweep), "paper", "run", enabled=log is not None)
    say = log or (lambda msg: None)

    def done(msg: str) -> None:
        bar.update(1)
        if bar.disable:
            say(msg)
        else:
            bar.write(msg)

    if jobs <= 1:
        try:
            return _run_here(specs, root, quick, sweep, done, model_path)
        finally:
            bar.close()
    saved = {k: os.environ.get(k) for k in _THREAD_VARS}
    for k in _THREAD_VARS:
        os.environ.setdefault(k, "1")
    try:
        records, sweep_res, interrupted = _run_pool(specs, root, jobs, quick, sweep, done, model_path)
    finally:
        bar.close()
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v
    return {s.key: records[s.key] for s in specs if s.key in records}, sweep_res, interrupted


def _run_here(specs, root: Path, quick: bool, sweep: bool, log, model_path) -> tuple[dict, dict | None, bool]:
    """run_all in this process, one run after the other."""
    records: dict = {}
    sweep_res = None
    try:
        if sweep:
            sweep_res = _sweep_job(quick)
            log("fig3 sweep " + ("done" if sweep_res.get("ok") else "FAILED"))
        for s in specs:
            records[s.key] = run_spec(s, root, model_path)
            log(_line(records[s.key]))
            if records[s.key].get("error") == "interrupted" or _get_ended(records[s.key]) == "interrupted":
                raise KeyboardInterrupt
    except KeyboardInterrupt:
        for s in specs:
            records.setdefault(s.key, _dead(s, root, "not run: interrupted"))
        return records, sweep_res, True
    return records, sweep_res, False


def _run_pool(
    specs, root: Path, jobs: int, quick: bool, sweep: bool, log, model_path
) -> tuple[dict, dict | None, bool]:
    """run_all over `jobs` spawned worker processes, longest runs first."""
    import multiprocessing as mp

    records: dict = {}
    sweep_res, interrupted = None, False
    with ProcessPoolExecutor(max_workers=jobs, mp_context=mp.get_context("spawn"), initializer=_worker_init) as pool:
        futs: dict = {}
        if sweep:
            futs[pool.submit(_sweep_job, quick)] = None
        # longest first (qp, long scenarios) so the pool drains evenly
        for s in sorted(specs, key=lambda s: -_cost(s)):
            futs[pool.submit(run_spec, s, root, model_path)] = s
        try:
            for f in as_completed(futs):
                s = futs[f]
                try:
                    res = f.result()
                except BaseException as exc:  # noqa: BLE001 - a dead worker
                    why = f"{type(exc).__name__}: {exc}"
                    res = {"ok": False, "error": why} if s is None else _dead(s, root, f"worker failed: {why}")
                if s is None:
                    sweep_res = res
                    log("fig3 sweep " + ("done" if res.get("ok") else "FAILED"))
                else:
                    records[s.key] = res
                    log(_line(res))
        except KeyboardInterrupt:
            interrupted = True
            for f in futs:
                f.cancel()
            pool.shutdown(wait=False, cancel_futures=True)
            for s in specs:
                records.setdefault(s.key, _dead(s, root, "not run: interrupted"))
    return records, sweep_res, interrupted


def _get_ended(rec: dict):
    return (rec.get("summary") or {}).get("ended")


def _cost(s: RunSpec) -> float:
    over = s.override_dict()
    d = float(over.get("trajectory.duration", 10.0))
    return d * (3.0 if over.get("controller.method") in ("qp", "gp") else 1.0)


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


def _line(rec: dict) -> str:
    s = rec["summary"] or {}
    w = rec.get("wall_s")
    return (
        f"{rec['key']:<40} {s.get('ended', '?'):<10} {s.get('verdict', FAIL)}"
        + (f" ({'; '.join(s.get('failed') or [])})" if s.get("verdict") != PASS else "")
        + (f"  {w:.1f} s" if w is not None else "")
    )
