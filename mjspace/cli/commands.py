"""The `mjspace` command: one handler per subcommand, and main() mapping errors to exit codes.

Exit status: 0 success; 1 the run stopped on a fault, tore its welds, or failed
validation; 2 bad input (unknown scenario, malformed or out-of-range value, missing
model); 130 interrupted. Errors print one paragraph and no traceback (`--debug` shows it).
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

from ..errors import ConfigError, MjspaceError, ModelError, QuaternionError, UnreachableError
from ..recorders import run_folder
from .parser import build_parser, parse_value

__all__ = ["main"]

EXIT_OK, EXIT_FAIL, EXIT_USAGE, EXIT_INTERRUPTED = 0, 1, 2, 130


def _scenario_from_args(args):
    from ..scenario.toml_io import load_scenario, with_overrides

    sc = load_scenario(args.scenario)
    over = {}
    for flag, key in (
        ("controller", "controller.method"),
        ("index", "controller.index"),
        ("duration", "trajectory.duration"),
        ("alpha", "controller.alpha"),
        ("rate_limit", "controller.rate_limit"),
        ("frame", "trajectory.frame"),
        ("solver", "controller.solver"),
    ):
        val = getattr(args, flag, None)
        if val is not None:
            over[key] = val
    for item in getattr(args, "set", []):
        if "=" not in item:
            raise ConfigError("--set", f"{item!r} is not KEY=VALUE", "e.g. --set controller.feedback_gain=8")
        k, v = item.split("=", 1)
        over[k.strip()] = parse_value(v.strip())
    return with_overrides(sc, **over) if over else sc


def _cmd_run(args) -> int:
    from ..sim.runner import execute

    sc = _scenario_from_args(args)
    outcome = execute(
        sc,
        args.out,
        mcap=not args.no_mcap,
        rerun=not args.no_rerun,
        progress=not args.quiet,
        model_path=args.model,
    )
    s = outcome.summary
    print(_run_report(outcome.out_dir, s))
    if s["ended"] == "interrupted":
        return EXIT_INTERRUPTED
    return EXIT_OK if s["valid"] else EXIT_FAIL


def _run_report(out_dir: Path, s: dict) -> str:
    m, tr, jr, so, t = s["manipulability"], s["tracking"], s["joint_rates"], s["solver"], s["timing"]
    lines = [
        f"run folder: {out_dir}",
        f"ended: {s['ended']}"
        + (
            f" at step {s['stopped_at']['step']} (t = {s['stopped_at']['time']:.3f} s): {s['stopped_at']['cause']}"
            if s.get("stopped_at")
            else ""
        ),
        f"valid: {s['valid']}" + ("" if s["valid"] else f" ({s['invalid_reason']})"),
        f"{m['index']}: initial {m.get('initial', float('nan')):.4g}, final {m.get('final', float('nan')):.4g}, "
        f"mean {m.get('mean', float('nan')):.4g}, final/initial {m.get('final_over_initial') or float('nan'):.4f}",
        f"tracking error: position max {_mm(tr['position_m']['max'])} mm (rms {_mm(tr['position_m']['rms'])} mm), "
        f"orientation max {_num(tr['orientation_rad']['max'])} rad",
        f"joint rates: max commanded {_num(jr['max_commanded'])} rad/s, max actual {_num(jr['max_actual'])} rad/s "
        f"(limit {jr['limit']}); steps commanding beyond the limit: {jr['commanded_limit_violations']}",
        f"solver: {so['status_counts']}; relaxed steps {so['relaxed_steps']}; max equality miss "
        f"{_num(so['max_equality_miss'])}",
        f"welds: max {_num(s['welds']['max_position_m'])} m, {_num(s['welds']['max_rotation_rad'])} rad; "
        f"momentum: max |P| {_num(s['momentum']['max_abs_P'])} kg m/s, "
        f"max |L| {_num(s['momentum']['max_abs_L'])} N m s",
        f"validation: {'pass' if s['validation']['passed'] else 'FAIL'}; wall {t['wall_time_s']:.2f} s, "
        f"real-time factor {_num(t['real_time_factor'])}, control step median {_num(t['control_step_median_us'])} us",
    ]
    return "\n".join(lines)


def _mm(x):
    return "n/a" if x is None else f"{x * 1e3:.4g}"


def _num(x):
    return "n/a" if x is None else f"{x:.4g}"


def _cmd_validate(args) -> int:
    import numpy as np

    from ..sim.validation import format_checks, validate_trace

    target = Path(args.target)
    if target.is_dir():
        ts = target / run_folder.TIMESERIES
        if not ts.exists():
            raise ConfigError("target", f"{target} has no timeseries.npz", "a run folder written by `mjspace run`")
        rows = dict(np.load(ts))
        source = str(target)
    else:
        from ..sim.runner import execute

        args.scenario = args.target
        args.set = []
        sc = _scenario_from_args(args)
        import tempfile

        with tempfile.TemporaryDirectory() as tmp:
            outcome = execute(sc, Path(tmp) / "run", mcap=False, rerun=False)
        rows = outcome.result.trace.rows
        source = f"scenario {sc.name} ({sc.controller.method}, {sc.trajectory.duration} s)"
    checks = validate_trace(rows)
    ok = all(c.passed for c in checks)
    if args.json:
        print(json.dumps({"source": source, "passed": ok, "checks": [c.to_dict() for c in checks]}, indent=2))
    else:
        print(f"validation of {source}")
        print(format_checks(checks))
        print(f"verdict: {'PASS' if ok else 'FAIL'}")
    return EXIT_OK if ok else EXIT_FAIL


def _cmd_model(args) -> int:
    from ..sim.modelcheck import model_report

    if args.write:
        from ..robot.description import ROBOT_NAMES, packaged_robot
        from ..sim.mjcf import write_mjcf

        for name in ROBOT_NAMES:
            for path in write_mjcf(robot=packaged_robot(name)):
                print(f"wrote {path}")
    text, ok = model_report(args.model)
    print(text)
    return EXIT_OK if ok else EXIT_FAIL


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    debug = "--debug" in argv
    argv = [a for a in argv if a != "--debug"]
    try:
        # bench and paper own their options: hand everything after the word straight over
        if argv[:1] == ["bench"]:
            from ..bench.benchmarks import main as bench_main

            return bench_main(argv[1:])
        if argv[:1] == ["paper"]:
            from ..paper.report import main as paper_main

            return paper_main(argv[1:])
        parser = build_parser()
        args = parser.parse_args(argv)
        if args.command is None:
            parser.print_help()
            return EXIT_USAGE
        if args.command == "run":
            return _cmd_run(args)
        if args.command == "validate":
            return _cmd_validate(args)
        if args.command == "model":
            return _cmd_model(args)
        if args.command == "inspect":
            from ..recorders.inspect import inspect

            print(inspect(args.path))
            return EXIT_OK
        if args.command == "bench":
            from ..bench.benchmarks import main as bench_main

            return bench_main(args.rest)
        if args.command == "paper":
            from ..paper.report import main as paper_main

            return paper_main(args.rest)
        raise ConfigError("command", f"unknown command {args.command!r}", "model, run, validate, inspect, bench, paper")
    except (ConfigError, ModelError, UnreachableError, QuaternionError) as exc:
        if debug:
            raise
        print(f"mjspace: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except MjspaceError as exc:
        if debug:
            raise
        print(f"mjspace: error: {exc}", file=sys.stderr)
        return EXIT_FAIL
    except KeyboardInterrupt:
        print("mjspace: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
