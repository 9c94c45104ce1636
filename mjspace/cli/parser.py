"""The `mjspace` command line: argparse with bad usage reported as a ConfigError (exit 2)."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from ..errors import ConfigError
from ..scenario import names

__all__ = ["build_parser", "parse_value"]


class _Parser(argparse.ArgumentParser):
    """argparse that reports bad usage through our ConfigError path (exit 2, one paragraph)."""

    def error(self, message):
        raise ConfigError("command line", message, f"see `{self.prog} --help`")


def _scenario_help() -> str:
    from ..scenario.toml_io import scenario_names

    return ", ".join(scenario_names())


def build_parser() -> argparse.ArgumentParser:
    p = _Parser(prog="mjspace", description="Cooperative manipulation by free-floating multi-arm space robots.")
    p.add_argument("--debug", action="store_true", help="show tracebacks")
    sub = p.add_subparsers(dest="command", parser_class=_Parser)

    m = sub.add_parser("model", help="check the MJCF against the analytical model; --write regenerates mjcf/")
    m.add_argument(
        "-w", "--write", action="store_true", help="regenerate the packaged robots' MJCF (mjcf/, mjcf/<robot>/)"
    )
    m.add_argument("--model", type=Path, default=None, help="MJCF file (default: mjspace/robot/mjcf/scene.xml)")

    r = sub.add_parser(
        "run",
        help="simulate a scenario and write a run folder",
        description=f"Simulate a scenario. Scenarios: {_scenario_help()}, or a path to a .toml file.",
    )
    r.add_argument("scenario", help=f"one of: {_scenario_help()}; or FILE.toml")
    r.add_argument(
        "--controller", choices=names.METHODS, help="qp (paper's QP), pi (pseudoinverse), gp (gradient projection)"
    )
    r.add_argument("--index", choices=names.INDICES, help="manipulability index")
    r.add_argument("--duration", type=float, help="[s]")
    r.add_argument("--alpha", type=float, help="QP weight of the manipulability gradient")
    r.add_argument("--rate-limit", type=float, help="joint-rate limit [rad/s]")
    r.add_argument("--frame", choices=names.FRAMES, help="frame the reference is given in")
    r.add_argument("--solver", choices=names.SOLVERS, help="QP solver")
    r.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="any scenario field, e.g. --set controller.feedback_gain=8 (TOML value syntax)",
    )
    r.add_argument("--out", type=Path, help="run folder (default: runs/<scenario>-<controller>-<UTC time>)")
    r.add_argument("--no-mcap", action="store_true", help="do not write run.mcap")
    r.add_argument("--no-rerun", action="store_true", help="do not write run.rrd")
    r.add_argument("--model", type=Path, default=None, help="MJCF file (default: the scenario's [robot])")
    r.add_argument("--quiet", action="store_true", help="no progress output")

    v = sub.add_parser("validate", help="momentum-conservation verdict for a run folder or a scenario")
    v.add_argument("target", help="a run folder (with timeseries.npz) or a scenario name / .toml file")
    v.add_argument("--duration", type=float, help="[s], when running a scenario")
    v.add_argument("--controller", choices=names.METHODS)
    v.add_argument("--json", action="store_true", help="print the checks as JSON")

    i = sub.add_parser("inspect", help="channels, counts, duration and summary of a run folder or .mcap")
    i.add_argument("path", type=Path)

    b = sub.add_parser("bench", help="control-step and closed-loop benchmarks", add_help=False)
    b.add_argument("rest", nargs=argparse.REMAINDER)

    pa = sub.add_parser("paper", help="reproduce the paper's experiments into a report", add_help=False)
    pa.add_argument("rest", nargs=argparse.REMAINDER)
    return p


def parse_value(text: str) -> Any:
    import tomllib

    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text  # a bare word: a string
