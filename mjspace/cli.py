"""The `mjspace` command.

Exit status: 0 success; 1 the run stopped on a fault, tore its welds, or failed
validation; 2 bad input (unknown scenario, malformed or out-of-range value, missing
model); 130 interrupted. Errors print one paragraph and no traceback (`--debug` shows it).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from .errors import ConfigError, MjspaceError, ModelError, QuaternionError, UnreachableError

__all__ = ["main"]

EXIT_OK, EXIT_FAIL, EXIT_USAGE, EXIT_INTERRUPTED = 0, 1, 2, 130


class _Parser(argparse.ArgumentParser):
    """argparse that reports bad usage through our ConfigError path (exit 2, one paragraph)."""

    def error(self, message):
        raise ConfigError("command line", message, f"see `{self.prog} --help`")


def _scenario_help() -> str:
    from .scenario_io import scenario_names

    return ", ".join(scenario_names())


def _build_parser() -> argparse.ArgumentParser:
    p = _Parser(prog="mjspace", description="Cooperative manipulation by free-floating multi-arm space robots.")
    p.add_argument("--debug", action="store_true", help="show tracebacks")
    sub = p.add_subparsers(dest="command", parser_class=_Parser)

    m = sub.add_parser("model", help="check the MJCF against the analytical model; --write regenerates mjcf/")
    m.add_argument("-w", "--write", action="store_true", help="regenerate the packaged robots' MJCF (mjcf/, mjcf/<robot>/)")
    m.add_argument("--model", type=Path, default=None, help="MJCF file (default: mjcf/scene.xml)")

    r = sub.add_parser("run", help="simulate a scenario and write a run folder",
                       description=f"Simulate a scenario. Scenarios: {_scenario_help()}, or a path to a .toml file.")
    r.add_argument("scenario", help=f"one of: {_scenario_help()}; or FILE.toml")
    r.add_argument("--controller", choices=["qp", "pi", "gp"], help="qp (paper's QP), pi (pseudoinverse), "
                   "gp (gradient projection)")
    r.add_argument("--index", choices=["mw", "ms"], help="manipulability index")
    r.add_argument("--duration", type=float, help="[s]")
    r.add_argument("--alpha", type=float, help="QP weight of the manipulability gradient")
    r.add_argument("--rate-limit", type=float, help="joint-rate limit [rad/s]")
    r.add_argument("--frame", choices=["inertial", "base"], help="frame the reference is given in")
    r.add_argument("--solver", choices=["osqp", "daqp"], help="QP solver")
    r.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="any scenario field, e.g. --set controller.feedback_gain=8 (TOML value syntax)")
    r.add_argument("--out", type=Path, help="run folder (default: runs/<scenario>-<controller>-<UTC time>)")
    r.add_argument("--no-mcap", action="store_true", help="do not write run.mcap")
    r.add_argument("--no-rerun", action="store_true", help="do not write run.rrd")
    r.add_argument("--model", type=Path, default=None, help="MJCF file (default: the scenario's [robot])")
    r.add_argument("--quiet", action="store_true", help="no progress output")

    v = sub.add_parser("validate", help="momentum-conservation verdict for a run folder or a scenario")
    v.add_argument("target", help="a run folder (with timeseries.npz) or a scenario name / .toml file")
    v.add_argument("--duration", type=float, help="[s], when running a scenario")
    v.add_argument("--controller", choices=["qp", "pi", "gp"])
    v.add_argument("--json", action="store_true", help="print the checks as JSON")

    i = sub.add_parser("inspect", help="channels, counts, duration and summary of a run folder or .mcap")
    i.add_argument("path", type=Path)

    b = sub.add_parser("bench", help="control-step and closed-loop benchmarks", add_help=False)
    b.add_argument("rest", nargs=argparse.REMAINDER)

    pa = sub.add_parser("paper", help="reproduce the paper's experiments into a report", add_help=False)
    pa.add_argument("rest", nargs=argparse.REMAINDER)
    return p


def _parse_value(text: str):
    import tomllib

    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text  # a bare word: a string


def _scenario_from_args(args):
    from .scenario_io import load_scenario, with_overrides

    sc = load_scenario(args.scenario)
    over = {}
    for flag, key in (("controller", "controller.method"), ("index", "controller.index"),
                      ("duration", "trajectory.duration"), ("alpha", "controller.alpha"),
                      ("rate_limit", "controller.rate_limit"), ("frame", "trajectory.frame"),
                      ("solver", "controller.solver")):
        val = getattr(args, flag, None)
        if val is not None:
            over[key] = val
    for item in getattr(args, "set", []):
        if "=" not in item:
            raise ConfigError("--set", f"{item!r} is not KEY=VALUE", "e.g. --set controller.feedback_gain=8")
        k, v = item.split("=", 1)
        over[k.strip()] = _parse_value(v.strip())
    return with_overrides(sc, **over) if over else sc


def _cmd_run(args) -> int:
    from .runner import execute

    sc = _scenario_from_args(args)
    outcome = execute(sc, args.out, mcap=not args.no_mcap, rerun=not args.no_rerun, progress=not args.quiet,
                      model_path=args.model)
    s = outcome.summary
    print(_run_report(outcome.out_dir, s))
    if s["ended"] == "interrupted":
        return EXIT_INTERRUPTED
    return EXIT_OK if s["valid"] else EXIT_FAIL


def _run_report(out_dir: Path, s: dict) -> str:
    m, tr, jr, so, t = s["manipulability"], s["tracking"], s["joint_rates"], s["solver"], s["timing"]
    lines = [
        f"run folder: {out_dir}",
        f"ended: {s['ended']}" + (f" at step {s['stopped_at']['step']} (t = {s['stopped_at']['time']:.3f} s): "
                                  f"{s['stopped_at']['cause']}" if s.get("stopped_at") else ""),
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
        f"momentum: max |P| {_num(s['momentum']['max_abs_P'])} kg m/s, max |L| {_num(s['momentum']['max_abs_L'])} N m s",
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

    from .validation import format_checks, validate_trace

    target = Path(args.target)
    if target.is_dir():
        ts = target / "timeseries.npz"
        if not ts.exists():
            raise ConfigError("target", f"{target} has no timeseries.npz", "a run folder written by `mjspace run`")
        rows = dict(np.load(ts))
        source = str(target)
    else:
        from .runner import execute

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
    from .modelcheck import model_report

    if args.write:
        from .mjcf import write_mjcf
        from .robot import ROBOT_NAMES

        for name in ROBOT_NAMES:
            for path in write_mjcf(robot_name=name):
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
            from .bench import main as bench_main

            return bench_main(argv[1:])
        if argv[:1] == ["paper"]:
            from .report import main as paper_main

            return paper_main(argv[1:])
        parser = _build_parser()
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
            from .inspect_run import inspect

            print(inspect(args.path))
            return EXIT_OK
        if args.command == "bench":
            from .bench import main as bench_main

            return bench_main(args.rest)
        if args.command == "paper":
            from .report import main as paper_main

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


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
