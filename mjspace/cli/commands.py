"""The `mjspace` command: one handler per subcommand, and main() mapping errors to exit codes.

Exit status: 0 PASS; 1 FAIL: a run (or a validated run folder) that did not complete,
faulted, tore its welds or failed a validation check, or a model that disagrees; 2 bad
input (unknown scenario, malformed or out-of-range value, a model that is not the
analytical model's robot, a missing, corrupt or truncated file, an unwritable --out);
130 interrupted. Errors print one paragraph and no traceback (`--debug` shows it).
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

from ..errors import ConfigError, LogError, MjspaceError, ModelError, QuaternionError, UnreachableError
from .parser import build_parser, parse_value

__all__ = ["main"]

EXIT_OK, EXIT_FAIL, EXIT_USAGE, EXIT_INTERRUPTED = 0, 1, 2, 130


def _quiet_stdout() -> None:
    """Point stdout at /dev/null so the interpreter's final flush does not complain about the pipe."""
    import os

    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
    except (OSError, ValueError):
        pass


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
    from ..sim.runner import execute, prepare_out_dir
    from .parser import parse_address
    from .views import open_hints

    sc = _scenario_from_args(args)
    live = None
    if args.foxglove is not None:
        from ..recorders import LiveServer

        if args.no_mcap:
            raise ConfigError("--foxglove", "serves the MCAP recorder's channels", "drop --no-mcap")
        host, port = parse_address(args.foxglove)
        live = LiveServer(
            host=host,
            port=port,
            announce=lambda url: print(
                f"serving the run to Foxglove at {url} (Open connection > Foxglove WebSocket)", file=sys.stderr
            ),
        )
    if (args.spawn or args.connect) and args.no_rerun:
        raise ConfigError("--spawn/--connect", "stream the Rerun recorder's data", "drop --no-rerun")
    out_dir = prepare_out_dir(sc, args.out, overwrite=args.overwrite)
    outcome = execute(
        sc,
        out_dir,
        mcap=not args.no_mcap,
        rerun=not args.no_rerun,
        progress=not args.quiet,
        model_path=args.model,
        log_every=args.log_every,
        live=live,
        spawn=args.spawn,
        connect=args.connect,
    )
    s = outcome.summary
    print(_run_report(outcome.out_dir, s))
    print("\n".join(open_hints(outcome.out_dir, mcap=not args.no_mcap, rerun=not args.no_rerun)))
    return _exit_code(s["ended"], s["verdict"])


def _exit_code(ended: str, verdict: str) -> int:
    if ended == "interrupted":
        return EXIT_INTERRUPTED
    return EXIT_OK if verdict == "PASS" else EXIT_FAIL


def _relaxed_line(s: dict) -> str | None:
    """When the QP relaxed the task: what that means, with the feasibility figure and the max error."""
    so, tr, jr = s["solver"], s["tracking"], s["joint_rates"]
    n, steps = so["relaxed_steps"], max(s["steps"] - 1, 1)  # the last step commands nothing
    if not n:
        return None
    feas = so.get("feasibility")
    share = (
        f"{100 * feas['fraction_infeasible_at_limit']:.0f} % of the steps (linear program)"
        if feas
        else f"{100 * n / steps:.0f} % of the steps ({n} of {steps} relaxed)"
    )
    task = "full-pose" if s["parameters"]["trajectory"]["pose"] == "full" else "position"
    return (
        f"note: the {jr['limit']:g} rad/s rate limit cannot meet the {task} task on {share}, so the target "
        f"was slowed there: max target position error {_mm(tr['position_m']['max'])} mm"
    )


def _run_report(out_dir: Path, s: dict) -> str:
    m, tr, jr, so, t = s["manipulability"], s["tracking"], s["joint_rates"], s["solver"], s["timing"]
    stop = s.get("stopped_at")
    lines = [
        f"ended: {s['ended']}"
        + (f" at step {stop['step']} (t = {stop['time']:.3f} s): {stop['cause']}" if stop else ""),
        f"verdict: {s['verdict']}",
        *(f"  failed: {f}" for f in s["failed"]),
    ]
    relaxed = _relaxed_line(s)
    if relaxed:
        lines.append(relaxed)
    lines += [
        f"run folder: {out_dir}",
        f"{m['index']}: initial {m.get('initial', float('nan')):.4g}, final {m.get('final', float('nan')):.4g}, "
        f"mean {m.get('mean', float('nan')):.4g}, final/initial {m.get('final_over_initial') or float('nan'):.4f}",
        f"tracking error: position max {_mm(tr['position_m']['max'])} mm (rms {_mm(tr['position_m']['rms'])} mm), "
        f"orientation max {_num(tr['orientation_rad']['max'])} rad",
        f"joint rates: max commanded {_num(jr['max_commanded'])} rad/s, max actual {_num(jr['max_actual'])} rad/s "
        f"(limit {jr['limit']}); steps commanding beyond the limit: {jr['commanded_limit_violations']}",
        f"solver ({s['parameters']['controller']['solver']}): {so['status_counts']}; relaxed steps "
        f"{so['relaxed_steps']}; {so['solves']} solves, {so['capped_solves']} capped, {so['failed_solves']} failed, "
        f"{so['fallback_steps']} fallback steps; iterations per step median "
        f"{_num(so['iterations_per_step']['median'])}, max {so['iterations_per_step']['max']}; "
        f"max equality miss {_num(so['max_equality_miss'])}",
        f"welds: max {_num(s['welds']['max_position_m'])} m, {_num(s['welds']['max_rotation_rad'])} rad; "
        f"momentum: max |P| {_num(s['momentum']['max_abs_P'])} kg m/s, "
        f"max |L| {_num(s['momentum']['max_abs_L'])} N m s",
        _limits_line(s),
        f"validation: {'PASS' if s['validation']['passed'] else 'FAIL'} ({len(s['validation']['checks'])} checks); "
        f"wall {t['wall_time_s']:.2f} s, real-time factor {_num(t['real_time_factor'])}, control step median "
        f"{_num(t['control_step_median_us'])} us",
    ]
    return "\n".join(lines)


def _limits_line(s: dict) -> str:
    """The base's rotation, the closest checked geometry pair and the smallest joint-range margin."""
    b, c, j = s.get("base_attitude") or {}, s.get("clearance") or {}, s.get("joint_ranges") or {}
    return (
        f"limits: base turned {_num(b.get('rotation_max_rad'))} rad; closest pair {_num(c.get('min_m'))} m "
        f"({c.get('min_pair')}); joint-range margin {_num(j.get('min_margin_rad'))} rad ({j.get('joint')})"
    )


def _mm(x):
    return "n/a" if x is None else f"{x * 1e3:.4g}"


def _num(x):
    return "n/a" if x is None else f"{x:.4g}"


def _cmd_validate(args) -> int:
    from ..sim.replay import validate_run

    target = Path(args.target)
    if target.is_dir() or not _is_scenario(args.target):
        result = validate_run(target)
        ended = result.ended
    else:
        import tempfile

        from ..sim.runner import execute

        args.scenario = args.target
        args.set = []
        sc = _scenario_from_args(args)
        with tempfile.TemporaryDirectory() as tmp:
            outcome = execute(sc, Path(tmp) / "run", mcap=False, rerun=False, progress=not args.quiet)
            result = validate_run(outcome.out_dir)
            result.run_dir = Path(f"scenario {sc.name} ({sc.controller.method}, {sc.trajectory.duration} s)")
        ended = outcome.summary["ended"]
    print(json.dumps(result.to_dict(), indent=2) if args.json else result.format())
    return _exit_code(ended, result.verdict)


def _is_scenario(text: str) -> bool:
    """A validate target meant as a scenario: a packaged name or a .toml file (else: a run folder)."""
    from ..scenario.toml_io import scenario_names

    return text in scenario_names() or text.endswith(".toml")


def _cmd_model(args) -> int:
    from ..robot.description import ROBOT_NAMES, packaged_robot
    from ..sim.mjcf_reader import load_robot
    from ..sim.modelcheck import model_report

    if args.write:
        from ..sim.mjcf import write_mjcf

        for name in ROBOT_NAMES:
            for path in write_mjcf(robot=packaged_robot(name)):
                print(f"wrote {path}")

    robot, own = load_robot(args.robot) if args.robot in ROBOT_NAMES else load_robot(mjcf=args.robot)
    text, ok = model_report(args.model or own, robot=robot)
    print(text)
    return EXIT_OK if ok else EXIT_FAIL  # the comparison is this command's check


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    debug = "--debug" in argv
    argv = [a for a in argv if a != "--debug"]
    try:
        # bench, paper and sweep own their options: hand everything after the word straight over
        if argv[:1] == ["bench"]:
            from ..bench.benchmarks import main as bench_main

            return bench_main(argv[1:])
        if argv[:1] == ["paper"]:
            from ..paper.report import main as paper_main

            return paper_main(argv[1:])
        if argv[:1] == ["sweep"]:
            from ..sweep.cli import main as sweep_main

            return sweep_main(argv[1:])
        if argv[:1] == ["budgets"]:
            from ..sim.budgets import main as budgets_main

            return budgets_main(argv[1:])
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
            from .views import cmd_inspect

            return cmd_inspect(args)
        if args.command == "plot":
            from .views import cmd_plot

            return cmd_plot(args)
        if args.command == "render":
            from .views import cmd_render

            return cmd_render(args)
        if args.command == "bench":
            from ..bench.benchmarks import main as bench_main

            return bench_main(args.rest)
        if args.command == "paper":
            from ..paper.report import main as paper_main

            return paper_main(args.rest)
        raise ConfigError(
            "command",
            f"unknown command {args.command!r}",
            "model, run, validate, inspect, plot, render, bench, paper, sweep, budgets",
        )
    except BrokenPipeError:  # `mjspace inspect RUN | head -1`: the reader left; say nothing
        _quiet_stdout()
        return EXIT_OK
    except (ConfigError, ModelError, UnreachableError, QuaternionError, LogError) as exc:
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
