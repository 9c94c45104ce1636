"""The `mjspace` command line: argparse with bad usage reported as a ConfigError (exit 2)."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from ..errors import ConfigError
from ..scenario import names

__all__ = ["build_parser", "parse_value", "parse_size", "parse_address"]


class _Parser(argparse.ArgumentParser):
    """argparse that reports bad usage through our ConfigError path (exit 2, one paragraph)."""

    def error(self, message):
        raise ConfigError("command line", message, f"see `{self.prog} --help`")


def _version() -> str:
    from importlib import metadata

    try:
        return metadata.version("mjspace")
    except metadata.PackageNotFoundError:  # running from a source tree that was never installed
        return "unknown (not installed)"


def _scenario_help() -> str:
    from ..scenario.toml_io import scenario_names

    return ", ".join(scenario_names())


_PASS_THROUGH = {
    "bench": "control-step and closed-loop benchmarks",
    "paper": "reproduce the paper's experiments into a report",
    "sweep": "run a sweep file on a process pool or Ray; `sweep report DIR` draws it",
    "budgets": "measure the validation budgets on the packaged scenarios; --write stores them",
}


def _add_model(sub) -> None:
    m = sub.add_parser("model", help="check the MJCF against the analytical model; --write regenerates mjcf/")
    m.add_argument(
        "-w", "--write", action="store_true", help="regenerate the packaged robots' MJCF (mjcf/, mjcf/<robot>/)"
    )
    m.add_argument(
        "--robot",
        default="paper",
        metavar="NAME|FILE",
        help="the analytical model's robot: a packaged robot (paper, three_arm, single_arm) or an MJCF file "
        "read by the robot convention (default: paper)",
    )
    m.add_argument("--model", type=Path, default=None, help="MJCF file held against it (default: the robot's own)")


def build_parser() -> argparse.ArgumentParser:
    p = _Parser(prog="mjspace", description="Cooperative manipulation by free-floating multi-arm space robots.")
    p.add_argument("--debug", action="store_true", help="show tracebacks")
    p.add_argument("--version", action="version", version=f"mjspace {_version()}")
    sub = p.add_subparsers(dest="command", parser_class=_Parser)

    _add_model(sub)

    _add_run(sub)

    v = sub.add_parser("validate", help="recompute a run's momentum and welds from its logged states; the verdict")
    v.add_argument(
        "target",
        help="a run folder (timeseries.npz and/or run.mcap), a .mcap file, or a scenario name / .toml file to run "
        "and validate",
    )
    v.add_argument("--duration", type=float, help="[s], when running a scenario")
    v.add_argument("--controller", choices=names.METHODS)
    v.add_argument("--json", action="store_true", help="print the checks as JSON")
    v.add_argument("--quiet", action="store_true", help="no progress bar when running a scenario")

    _add_views(sub)

    for name, text in _PASS_THROUGH.items():  # each parses its own arguments (its --help too)
        sub.add_parser(name, help=text, add_help=False).add_argument("rest", nargs=argparse.REMAINDER)
    return p


def _add_run(sub: Any) -> None:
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
    r.add_argument("--overwrite", action="store_true", help="replace the run in --out if it holds one")
    r.add_argument("--no-mcap", action="store_true", help="do not write run.mcap")
    r.add_argument("--no-rerun", action="store_true", help="do not write run.rrd")
    r.add_argument(
        "--log-every",
        type=_positive_int,
        default=1,
        metavar="N",
        help="the logs keep every N-th control step (default 1: all); timeseries.npz keeps every step",
    )
    r.add_argument(
        "--model",
        type=Path,
        default=None,
        help="MJCF file (default: the scenario's [robot]); it must describe the analytical model's robot "
        "(checked before the run)",
    )
    r.add_argument("--quiet", action="store_true", help="no progress output")
    r.add_argument(
        "--foxglove",
        nargs="?",
        const="127.0.0.1:8765",
        default=None,
        metavar="[HOST:]PORT",
        help="serve the run live to Foxglove over its WebSocket protocol (default 127.0.0.1:8765)",
    )
    r.add_argument("--spawn", action="store_true", help="start a Rerun viewer and stream the run into it")
    r.add_argument("--connect", metavar="HOST:PORT", help="stream the run to a running Rerun viewer (gRPC)")


def _add_views(sub: Any) -> None:
    """inspect, plot and render: the commands that look at a finished run."""
    i = sub.add_parser("inspect", help="what a run's logs hold (.mcap and .rrd) and its whole summary, grouped")
    i.add_argument("path", type=Path, help="a run folder, an .mcap or an .rrd file")
    i.add_argument("--json", action="store_true", help="print the report as one JSON object")

    pl = sub.add_parser("plot", help="one PNG figure of a run (path, tracking, manipulability, rates, momentum)")
    pl.add_argument("run_dir", type=Path)
    pl.add_argument("--out", type=Path, default=None, help="PNG file (default: RUN_DIR/run.png)")

    rd = sub.add_parser("render", help="an MP4 of a run: MuJoCo's offscreen renderer replaying the logged states")
    rd.add_argument("run_dir", type=Path)
    rd.add_argument("--out", type=Path, default=None, help="MP4 file (default: RUN_DIR/run.mp4)")
    rd.add_argument("--fps", type=int, default=30, help="frames per second of simulated time (real time)")
    rd.add_argument("--size", type=parse_size, default=(1280, 720), metavar="WxH", help="pixels (default 1280x720)")
    rd.add_argument("--quiet", action="store_true", help="no progress bar")


def parse_size(text: str) -> tuple[int, int]:
    """``WxH`` [pixels] for --size."""
    try:
        w, h = (int(x) for x in text.lower().split("x"))
    except ValueError:
        raise ConfigError("--size", f"{text!r} is not WIDTHxHEIGHT", "e.g. 1280x720") from None
    return w, h


def parse_address(text: str, default_host: str = "127.0.0.1") -> tuple[str, int]:
    """``[HOST:]PORT`` for --foxglove."""
    host, _, port = text.rpartition(":")
    try:
        p = int(port)
    except ValueError:
        raise ConfigError("--foxglove", f"{text!r} is not [HOST:]PORT", "e.g. 8765 or 0.0.0.0:8765") from None
    if not 0 <= p <= 65535:
        raise ConfigError("--foxglove", f"port {p}", "0..65535")
    return host or default_host, p


def parse_value(text: str) -> Any:
    import tomllib

    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text  # a bare word: a string


def _positive_int(text: str) -> int:
    """argparse type: an integer >= 1 (argparse turns the error into exit status 2)."""
    try:
        n = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number of control steps >= 1, got {text!r}") from None
    if n < 1:
        raise argparse.ArgumentTypeError(f"expected a whole number of control steps >= 1, got {n}")
    return n
