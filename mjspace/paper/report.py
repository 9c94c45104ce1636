"""`mjspace paper`: reproduce the paper's experiments (Figs. 3-9) and an ablation of its open readings.

    mjspace paper [--out DIR] [--quick] [--jobs N]

writes DIR (default runs/paper-<UTC time>/) with

    report.md         figures, the claims table, the ablation table, every run's verdict, wall time
    report.json       the same tables as data
    figures/*.png     Figs. 3-9, the ablation and the predicted-base-twist figure
    runs/<key>/       one run folder per closed-loop run (summary.json, timeseries.npz, ...)

The tables are functions of the run summaries (claims.py: one function per claim of the
paper, its rule in its docstring; tables.py: the ablation and the runs): every number in
them is computed from summary.json (plus the few trace-derived quantities in
report_extra.json, see experiments.py), never typed in, and
each "agree?" follows the rule printed beside it. Runs that fault, tear their welds or
raise are reported as such; the report is written whatever happens.

Exit status: 0 the report was written; 1 written, but a run raised an exception (a bug,
not a result: see its traceback in runs/<key>/report_extra.json); 2 bad usage; 130 interrupted
(the report of what finished is still written).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
import time
from collections.abc import Callable, Mapping
from datetime import UTC, datetime
from pathlib import Path

from ..sim.validation import PASS
from .claims import claims_table, rules_preamble
from .experiments import READINGS, Reading, RunSpec, load_record, load_trace, plan, run_all
from .extensions import extensions_section, extensions_table
from .figure_pool import processes_for_figures
from .figures import FIGURES, draw_figures
from .settings_tables import (
    both_settings_section,
    both_settings_table,
    readme_claims,
    search_section,
    search_table,
    sensitivity_section,
    sensitivity_table,
    setting_changes,
)
from .summaries import fmt, get, is_ok
from .tables import ablation_table, markdown_table, runs_table

__all__ = ["main", "reproduce", "rerender", "load_records", "write_report", "readme_section"]


def _git() -> str:
    root = Path(__file__).resolve().parents[2]  # the repository
    try:
        rev = subprocess.run(
            ["git", "rev-parse", "--short", "HEAD"], cwd=root, capture_output=True, text=True, timeout=5
        ).stdout.strip()
        dirty = subprocess.run(
            ["git", "status", "--porcelain", "--untracked-files=no"],
            cwd=root,
            capture_output=True,
            text=True,
            timeout=5,
        ).stdout.strip()
        return (rev or "unknown") + (" (uncommitted changes)" if dirty else "")
    except (OSError, subprocess.SubprocessError):
        return "unknown"


def _traces(records: Mapping[str, Mapping]) -> dict:
    """The readable time series of the records' run folders (more than one step each)."""
    traces = {}
    for k, r in records.items():
        try:
            tr = load_trace(r["out_dir"])
        except Exception:  # noqa: BLE001 - an unreadable trace is the same as none
            tr = None
        if tr is not None and len(tr.get("time", [])) > 1:
            traces[k] = tr
    return traces


def _header(settings: Mapping, records: Mapping, summaries: Mapping, walls: Mapping, sweep, fig_time: float) -> list:
    n_ok = sum(is_ok(s) for s in summaries.values())
    return [
        '# Reproduction of Xu, Luo, Wang, "Manipulability Optimization for Coordinated Motion Control of '
        'Multi-arm Space Robots"\n',
        f"Generated {settings.get('finished')} by `mjspace paper {' '.join(settings.get('argv', []))}` "
        f"(mjspace at {settings.get('git')}). Mode: **{'quick' if settings.get('quick') else 'full'}**; "
        f"durations {settings.get('durations')} s; alphas {settings.get('alphas')}.\n",
        f"**Wall time of the whole reproduction: {settings.get('wall_s', float('nan')):.1f} s** on "
        f"{settings.get('jobs')} worker process(es) ({os.cpu_count()} CPUs seen); {len(records)} closed-loop runs "
        f"({n_ok} PASS), the sum of their individual wall times "
        f"{sum(w for w in walls.values() if w):.1f} s; Fig. 3 sweep {fmt(get(sweep, 'data', 'wall_s'), '.1f')} s; "
        f"figures {fig_time:.1f} s. 1-min load average at start/end: "
        f"{fmt(get(settings, 'load_average', 'start'), 'g')}/{fmt(get(settings, 'load_average', 'end'), 'g')} "
        "(other processes on the machine inflate the wall times).\n",
    ]


def _failures(runs: list[dict], exceptions: Mapping) -> list:
    L = []
    failed = [r for r in runs if r["verdict"] != PASS]
    if failed:
        L.append(
            f"**{len(failed)} run(s) FAIL** (see the runs table): "
            + "; ".join(f"`{r['run']}` {r['ended']}, {r['verdict']}" for r in failed)
            + "\n"
        )
    if exceptions:
        L.append(
            "**Runs that raised an exception** (tracebacks in `runs/<key>/report_extra.json`): "
            + ", ".join(f"`{k}`" for k in exceptions)
            + "\n"
        )
    return L


def _code_hashes(summaries: Mapping, extras: Mapping) -> tuple[list, list, list]:
    """(source hashes, model hashes, the warning lines when the runs did not all use the same code)."""
    hashes = sorted({str(e.get("source_hash")) for e in extras.values() if e.get("source_hash")})
    models = sorted(
        {str(get(sm, "plant", "model_hash")) for sm in summaries.values() if get(sm, "plant", "model_hash")}
    )
    if len(hashes) <= 1 and len(models) <= 1:
        return hashes, models, []
    by: dict[tuple, list] = {}
    for k, sm in summaries.items():
        sig = (str(extras.get(k, {}).get("source_hash")), str(get(sm, "plant", "model_hash")))
        by.setdefault(sig, []).append(k)
    groups = sorted(by.items(), key=lambda kv: -len(kv[1]))
    return (
        hashes,
        models,
        [
            f"**Warning: the runs did not all use the same code**: {len(hashes)} distinct source hash(es) "
            f"and {len(models)} distinct MJCF model hash(es) (files changed on disk during the reproduction). "
            + "; ".join(
                f"source {h}, model {m}: {len(v)} run(s)" + (f" ({', '.join(v)})" if len(v) <= 5 else "")
                for (h, m), v in groups
            )
            + ".\n"
        ],
    )


def _claims_section(claims: list[dict]) -> list:
    L = rules_preamble()
    L.append(markdown_table(claims, ["claim", "figure", "ours", "agree", "why"]))
    return L


def _figures_section(made: Mapping, sweep) -> list:
    L = ["## Figures\n"]
    for name, (fname, caption) in FIGURES.items():
        if name in made:
            L.append(f"### {caption}\n\n![{caption}](figures/{fname})\n")
    L.append(_fig_notes(sweep))
    return L


def _ablation_section(abl: list[dict], readings) -> list:
    return [
        "## Ablation: the paper's open readings\n",
        "Each column is one reading of a choice the paper leaves open, run on the same claims "
        "(durations as above). Readings: " + "; ".join(f"**{r.name}**: {r.label}" for r in readings) + ".\n",
        "The summary's momentum check 'predicted base twist' is computed with the plant's judge, which always "
        "has the target, so it cannot see a controller whose model leaves the target out. The last row "
        "therefore takes the prediction of the controller's own momentum model "
        "(-H_bc^-1 H_mc thetadot at each recorded base pose, joint angles and rates, zero momentum; "
        "the judge computes it every step, the trace's `base_twist_pred_controller`) and compares it with "
        "the plant's base twist, relative to its "
        "peak, as the summary's check does. See the predicted-base-twist figure. In the base-frame reading "
        "the controller uses J_m and does not use its momentum model for the task, so the row shows what "
        "the unused model would predict.\n",
        markdown_table(abl),
    ]


def _runs_section(runs: list[dict], summaries: Mapping) -> list:
    return [
        "## Every run\n",
        "`ended`/`verdict` from summary.json (`ended`; `verdict` and `failed`, as `mjspace run` prints them); "
        "`validation` is "
        'summary["validation"] (failed checks listed); base twist error as in the ablation.\n',
        markdown_table(runs),
        f"Run folders: `runs/<run>/` under this directory. Package versions: "
        f"{get(next(iter(summaries.values()), {}), 'versions', default='n/a')}.\n",
    ]


def write_report(out_dir: Path, records: Mapping[str, Mapping], sweep: Mapping | None, settings: Mapping) -> Path:
    """Figures, report.md and report.json from run records (experiments.run_spec) and the sweep."""
    out_dir = Path(out_dir)
    summaries = {k: (r.get("summary") or {}) for k, r in records.items()}
    extras = {k: (r.get("extra") or {}) for k, r in records.items()}
    walls = {k: r.get("wall_s") for k, r in records.items()}
    traces = _traces(records)
    names = settings.get("readings") or [r.name for r in READINGS]
    readings = tuple(r for r in READINGS if r.name in names) or READINGS
    t0 = time.perf_counter()
    made, fig_errors = draw_figures(
        out_dir / "figures", summaries, traces, extras, sweep, readings, processes_for_figures()
    )
    fig_time = time.perf_counter() - t0
    claims = claims_table(summaries, extras, sweep, traces=traces)
    has_kin = any(k.startswith("kinematic-") for k in summaries)
    claims_kin = claims_table(summaries, extras, sweep, reading="kinematic", traces=traces) if has_kin else []
    both = both_settings_table(claims, claims_kin) if has_kin else []
    changes = setting_changes(both, summaries, traces) if has_kin else []
    sens = sensitivity_table(summaries)
    search, closest = search_table(summaries, extras)
    abl = ablation_table(summaries, extras, readings, traces=traces)
    runs = runs_table(summaries, extras, walls)
    exceptions = {k: r["error"] for k, r in records.items() if r.get("error")}
    hashes, models, hash_warning = _code_hashes(summaries, extras)
    settings = {**settings, "source_hashes": hashes, "model_hashes": models}
    L = _header(settings, records, summaries, walls, sweep, fig_time) + _failures(runs, exceptions) + hash_warning
    if fig_errors:
        L.append("**Figures that could not be drawn:** " + "; ".join(f"{k}: {v}" for k, v in fig_errors.items()) + "\n")
    L += both_settings_section(both, changes) if has_kin else _claims_section(claims)
    L += sensitivity_section(sens) + search_section(search, closest)
    L += _figures_section(made, sweep) + _ablation_section(abl, readings)
    L += extensions_section(summaries) + _runs_section(runs, summaries)
    (out_dir / "report.md").write_text("\n".join(L))
    data = {
        "settings": dict(settings),
        "claims": claims,
        "claims_kinematic": claims_kin,
        "claims_both": both,
        "setting_changes": changes,
        "sensitivity": sens,
        "search_7676": {"runs": search, "closest": closest},
        "ablation": abl,
        "runs": runs,
        "extensions": extensions_table(summaries),
        "figures": made,
        "figure_errors": fig_errors,
        "exceptions": exceptions,
        "sweep": {k: v for k, v in (get(sweep, "data") or {}).items() if k not in ("shapes",)} or sweep,
    }
    (out_dir / "report.json").write_text(json.dumps(data, indent=2, default=str) + "\n")
    return out_dir / "report.md"


def _fig_notes(sweep) -> str:
    notes = [
        "Notes on the figures:",
        "- Fig. 3: m^s with u = +x (the stretching direction); base at the origin; W = diag(1/0.5). "
        "'continuation' follows one branch from the min-norm grasp at x = 1.5 m with min-norm Newton steps "
        "(continuous in x); 'min-norm per x' solves the paper's min |theta| grasp at each x and jumps between "
        "branches. The reach limit is where grasp_configuration raises UnreachableError (bisected).",
        "- Figs. 6, 8 (b) and Fig. 5 divide m^s by its value at t = 0; all methods start from the same grasp.",
        "- Figs. 7, 9 show the commanded rates; the dashed lines are +-0.5 rad/s.",
        "- A dotted red vertical line marks where a run stopped early.",
    ]
    return "\n".join(notes) + "\n"


def readme_section(out_dir: str | Path, repo_root: str | Path | None = None) -> str:
    """Markdown for the README: the main figures (links relative to the repo root) and the claims table."""
    out_dir = Path(out_dir).resolve()
    root = Path(repo_root).resolve() if repo_root else Path(__file__).resolve().parents[2]
    try:
        rel = out_dir.relative_to(root).as_posix()
    except ValueError:
        rel = os.path.relpath(out_dir, root).replace(os.sep, "/")
    rep = json.loads((out_dir / "report.json").read_text())
    st = rep["settings"]
    L = [
        "## Reproducing the paper\n",
        f"`mjspace paper --out {rel}{' --quick' if st.get('quick') else ''}` "
        f"({'quick' if st.get('quick') else 'full'} mode, {st.get('jobs')} processes, "
        f"{st.get('wall_s', 0):.0f} s wall) runs Figs. 3-9 and an ablation of the readings the paper leaves open, "
        f"and writes [{rel}/report.md]({rel}/report.md).\n",
    ]
    for name in ("fig3", "fig4", "fig6", "fig7", "fig8", "fig9", "fig5", "settings"):
        if name in rep.get("figures", {}):
            fname, cap = FIGURES[name]
            L.append(f"![{cap}]({rel}/figures/{fname})\n")
    L += readme_claims(rep)
    L.append(
        f"Rules for 'agree', the why of each verdict, the sensitivity table, the ablation and every run's "
        f"verdict: [{rel}/report.md]({rel}/report.md).\n"
    )
    return "\n".join(L)


# ======================================================================================
# driver
# ======================================================================================


def _snapshot_mjcf(dest: Path) -> Path:
    """Copy the MJCF files to `dest` and return the scene there: every run of one reproduction
    then simulates the same plant even if the packaged MJCF changes on disk meanwhile."""
    import shutil

    from ..sim.plant import DEFAULT_MODEL

    dest.mkdir(parents=True, exist_ok=True)
    for f in Path(DEFAULT_MODEL).parent.glob("*.xml"):
        shutil.copy2(f, dest / f.name)
    return dest / Path(DEFAULT_MODEL).name


def _loadavg() -> float | None:
    try:
        return round(os.getloadavg()[0], 2)
    except (OSError, AttributeError):
        return None


def reproduce(
    out: str | Path,
    quick: bool = False,
    jobs: int = 2,
    durations: dict | None = None,
    duration_scale: float = 1.0,
    alphas: tuple[float, ...] | None = None,
    readings: tuple[Reading, ...] = READINGS,
    sweep: bool = True,
    log: Callable[[str], None] | None = None,
    argv: list[str] | None = None,
    groups: tuple[str, ...] = ("kinematic", "sensitivity", "search", "extensions"),
) -> Path:
    """Run everything into `out` and write the report; returns the path of report.md.

    `durations` (scenario -> s) and `duration_scale` shorten runs (tests); `alphas` the Fig. 5
    sweep; `readings` the ablation (the first is the baseline); `groups` the runs beyond them
    (experiments.plan: "kinematic", "sensitivity", "search").
    """
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    log = log or (lambda msg: None)
    load0 = _loadavg()
    t0 = time.perf_counter()
    specs: list[RunSpec] = plan(quick, durations, alphas, readings, duration_scale, groups)
    dur = {s.scenario: s.override_dict()["trajectory.duration"] for s in specs if s.group in ("main", "alpha")}
    al = sorted(
        {
            float(s.override_dict().get("controller.alpha", 35.0))
            for s in specs
            if s.group == "alpha" or s.key == "baseline-circle-qp"
        }
    )
    log(f"mjspace paper: {len(specs)} runs + Fig. 3 sweep on {jobs} process(es) into {out}")
    model = _snapshot_mjcf(out / "mjcf")
    records, sw, interrupted = run_all(
        specs, out / "runs", jobs=jobs, quick=quick, sweep=sweep, log=log, model_path=model
    )
    (out / "fig3_sweep.json").write_text(json.dumps(sw, default=str) + "\n")
    wall = time.perf_counter() - t0
    settings = {
        "quick": quick,
        "jobs": jobs,
        "durations": dur,
        "alphas": al,
        "duration_scale": duration_scale,
        "readings": [r.name for r in readings],
        "wall_s": wall,
        "interrupted": interrupted,
        "load_average": {"start": load0, "end": _loadavg()},
        "finished": datetime.now(UTC).strftime("%Y-%m-%d %H:%M:%S UTC"),
        "git": _git(),
        "argv": list(argv or []),
    }
    path = write_report(out, records, sw, settings)
    log(f"wrote {path} (wall {wall:.1f} s)")
    if interrupted:
        raise KeyboardInterrupt
    return path


def load_records(out: str | Path) -> dict:
    """The run records of a report folder, read back from runs/<key>/{summary,report_extra}.json."""
    out = Path(out)
    records = {}
    for d in sorted((out / "runs").iterdir()) if (out / "runs").is_dir() else []:
        rec = load_record(d) if d.is_dir() else None
        if rec is not None:
            records[rec.get("key", d.name)] = rec
    order = {k: i for i, k in enumerate(s.key for s in plan())}
    return dict(sorted(records.items(), key=lambda kv: order.get(kv[0], len(order))))


def rerender(out: str | Path) -> Path:
    """Rewrite report.md, report.json and the figures of an existing report folder from its run
    folders (nothing is run; the settings, wall time included, are those of the original)."""
    out = Path(out)
    old = json.loads((out / "report.json").read_text()) if (out / "report.json").exists() else {}
    sw_path = out / "fig3_sweep.json"
    sw = json.loads(sw_path.read_text()) if sw_path.exists() else None
    if sw is None and "continuation" in (old.get("sweep") or {}):  # older folders kept it only in report.json
        sw = {"ok": True, "data": old["sweep"]}
    settings = dict(old.get("settings") or {"quick": None, "jobs": None, "wall_s": float("nan")})
    settings["rerendered"] = datetime.now(UTC).strftime("%Y-%m-%d %H:%M:%S UTC")
    return write_report(out, load_records(out), sw, settings)


class _Parser(argparse.ArgumentParser):
    def error(self, message):
        from ..errors import ConfigError

        raise ConfigError("mjspace paper", message, "see `mjspace paper --help`")


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv[:1] == ["--"]:  # `mjspace paper -- --quick`: the CLI's REMAINDER passes the separator on
        argv = argv[1:]
    p = _Parser(
        prog="mjspace paper",
        description="Reproduce the paper's experiments (Figs. 3-9) and an ablation "
        "of its open readings into a report folder.",
    )
    p.add_argument("--out", type=Path, default=None, help="report folder (default: runs/paper-<UTC time>)")
    p.add_argument("--quick", action="store_true", help="short runs (2 s each) and a 3-point alpha sweep")
    p.add_argument("--jobs", type=int, default=2, help="worker processes (default 2; 1 runs in this process)")
    p.add_argument("--duration-scale", type=float, default=1.0, help=argparse.SUPPRESS)
    p.add_argument(
        "--no-ablation",
        action="store_true",
        help="only the paper's own runs (closed loop, kinematic) and the extensions: no ablation, sensitivity, search",
    )
    p.add_argument("--quiet", action="store_true", help="no progress lines")
    p.add_argument(
        "--report-only",
        action="store_true",
        help="rewrite the report and figures of an existing --out folder from its runs (runs nothing)",
    )
    from ..errors import ConfigError

    try:
        args = p.parse_args(argv)
        if args.jobs < 1:
            raise ConfigError("--jobs", f"{args.jobs} is not a positive integer", ">= 1")
        if not (args.duration_scale > 0 and math.isfinite(args.duration_scale)):
            raise ConfigError("--duration-scale", f"{args.duration_scale}", "> 0")
    except ConfigError as exc:
        print(f"mjspace: error: {exc}", file=sys.stderr)
        return 2
    if args.report_only:
        if args.out is None or not (args.out / "runs").is_dir():
            print("mjspace: error: --report-only needs --out DIR of an earlier `mjspace paper`", file=sys.stderr)
            return 2
        print(f"report: {rerender(args.out)}")
        return 0
    out = args.out or Path("runs") / f"paper-{datetime.now(UTC).strftime('%Y%m%dT%H%M%SZ')}"
    from ..sim.runner import writable_dir

    try:
        writable_dir(out)
    except ConfigError as exc:
        print(f"mjspace: error: {exc}", file=sys.stderr)
        return 2
    log = (lambda m: None) if args.quiet else (lambda m: print(m, file=sys.stderr, flush=True))
    try:
        path = reproduce(
            out,
            quick=args.quick,
            jobs=args.jobs,
            duration_scale=args.duration_scale,
            readings=READINGS[:1] if args.no_ablation else READINGS,
            groups=("kinematic", "extensions")
            if args.no_ablation
            else ("kinematic", "sensitivity", "search", "extensions"),
            log=log,
            argv=argv,
        )
    except KeyboardInterrupt:
        print(f"mjspace paper: interrupted; the report of what finished is in {out}", file=sys.stderr)
        return 130
    rep = json.loads((path.parent / "report.json").read_text())
    print(f"report: {path}")
    print(f"wall time: {rep['settings']['wall_s']:.1f} s")
    return 1 if rep.get("exceptions") else 0
