"""`mjspace sweep FILE --out DIR` and `mjspace sweep report DIR`.

Exit status: 0 every point ran and passed; 1 the sweep finished but some point failed a
check, faulted or raised (each is a row of the table with its cause); 2 bad input (the
sweep file, an axis, an option: nothing has run); 130 interrupted (the rows written so far
are kept; rerun the same command to finish).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from ..errors import ConfigError
from ..sim.validation import PASS

__all__ = ["main"]

USAGE = """mjspace sweep FILE --out DIR [--jobs N] [--ray [ADDRESS]] [--no-logs] [--limit N] [--quiet]
       mjspace sweep report DIR [--figures COL,COL,...] [--out REPORT_DIR]"""


class _Parser(argparse.ArgumentParser):
    def error(self, message):
        raise ConfigError(self.prog, message, f"see `{self.prog} --help`")


def _run_parser() -> argparse.ArgumentParser:
    p = _Parser(
        prog="mjspace sweep",
        usage=USAGE,
        description="Run every point of a sweep file on a process pool "
        "or a Ray cluster; one run folder and one Parquet row per point; rerun to resume.",
    )
    p.add_argument(
        "file",
        help="the sweep TOML (base scenario, [axes], mode, repeats), or a packaged sweep's name (grasp_population)",
    )
    p.add_argument("--out", type=Path, required=True, help="sweep folder (results.parquet, runs/, report)")
    p.add_argument(
        "--jobs",
        type=int,
        default=None,
        help="worker processes (default: the CPUs of this machine); with --ray: most points in flight",
    )
    p.add_argument(
        "--ray",
        nargs="?",
        const="local",
        default=None,
        metavar="ADDRESS",
        help="run on Ray: alone, a local Ray instance; or a cluster's address (auto, HOST:6379, "
        'ray://HOST:10001). Needs pip install -e ".[ray]"',
    )
    p.add_argument("--no-logs", action="store_true", help="no run.mcap / run.rrd in the run folders")
    p.add_argument("--limit", type=int, default=None, help="run only the first N points (file order)")
    p.add_argument("--quiet", action="store_true", help="no progress line")
    return p


def _report_parser() -> argparse.ArgumentParser:
    p = _Parser(
        prog="mjspace sweep report",
        description="A markdown page and PNG figures from a sweep folder's "
        "table: each swept field against the chosen figures, grouped by controller.",
    )
    p.add_argument("dir", type=Path, help="a sweep folder (with results.parquet)")
    p.add_argument(
        "--figures",
        default=None,
        help="comma-separated table columns (default: the sweep file's [report] figures, or a standard set)",
    )
    p.add_argument("--out", type=Path, default=None, help="where report.md and figures/ go (default: DIR)")
    return p


def _run(argv: list[str]) -> int:
    import os

    from .driver import Progress, run_sweep
    from .executors import Executor, LocalPool, RayExecutor
    from .spec import load_sweep

    args = _run_parser().parse_args(argv)
    if args.jobs is not None and args.jobs < 1:
        raise ConfigError("--jobs", f"{args.jobs} is not a positive integer", ">= 1")
    if args.limit is not None and args.limit < 1:
        raise ConfigError("--limit", f"{args.limit} is not a positive integer", ">= 1")
    spec = load_sweep(args.file)  # every point validated here: nothing runs on bad input
    source = Path(spec.source)
    if args.out.exists() and not args.out.is_dir():
        raise ConfigError("--out", f"{str(args.out)!r} is not a folder", "a folder (created if missing)")
    ex: Executor
    if args.ray is None:
        ex = LocalPool(args.jobs or os.cpu_count() or 1)
    else:
        ex = RayExecutor(None if args.ray == "local" else args.ray, num_cpus=args.jobs, jobs=args.jobs)
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "sweep.json").write_text(
        json.dumps(
            {
                "name": spec.name,
                "source": str(source),
                "axes": list(spec.axes),
                "mode": spec.mode,
                "repeats": spec.repeats,
                "points": len(spec.points),
                "figures": spec.figures,
                "thresholds": {k: list(v) for k, v in spec.thresholds.items()},
            },
            indent=2,
        )
        + "\n"
    )
    n = min(len(spec.points), args.limit or len(spec.points))
    print(
        f"sweep {spec.name}: {n} points"
        + (f" (first {n} of {len(spec.points)})" if n < len(spec.points) else "")
        + f" on {ex.name} into {args.out}",
        file=sys.stderr,
    )
    prog = Progress(n, 0, enabled=None if not args.quiet else False)
    res = run_sweep(
        spec,
        args.out,
        ex,
        logs=not args.no_logs,
        limit=args.limit,
        progress=prog,
        sweep_text=source.read_text(encoding="utf-8-sig"),
    )
    rate = 60.0 * res.ran / (res.wall_s - res.start_s) if res.ran and res.wall_s > res.start_s else float("nan")
    print(
        f"sweep {spec.name}: {res.skipped + res.ran}/{res.total} points done ({res.skipped} earlier, {res.ran} now: "
        f"{res.passed} PASS, {res.failed} FAIL); {res.wall_s:.1f} s wall, {rate:.2f} runs/min; "
        f"table {args.out / 'results.parquet'}"
    )
    if res.interrupted:
        print("mjspace sweep: interrupted; rerun the same command to finish", file=sys.stderr)
        return 130
    from .table import read_table

    t = read_table(args.out)
    mine = set(res.keys)
    verdicts = [v for k, v in zip(t.column("key").to_pylist(), t.column("verdict").to_pylist()) if k in mine]
    return 0 if len(verdicts) == len(mine) and all(v == PASS for v in verdicts) else 1


def _report(argv: list[str]) -> int:
    from .report import write_sweep_report

    args = _report_parser().parse_args(argv)
    figs = [f.strip() for f in args.figures.split(",") if f.strip()] if args.figures else None
    path = write_sweep_report(args.dir, figures=figs, out=args.out)
    print(f"report: {path}")
    return 0


def main(argv: list[str] | None = None) -> int:
    """Entry point of `mjspace sweep ...` (errors reach the caller: mjspace.cli prints them, exit 2)."""
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv[:1] == ["--"]:
        argv = argv[1:]
    if argv[:1] == ["report"]:
        return _report(argv[1:])
    return _run(argv)
