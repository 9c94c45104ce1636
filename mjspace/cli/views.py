"""The commands that look at a finished run: ``plot``, ``render``, ``inspect``, and the hints a run prints."""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

from ..errors import ConfigError, LogError

__all__ = ["cmd_plot", "cmd_render", "cmd_inspect", "open_hints"]


def _run_dir(path: Path) -> Path:
    if not path.is_dir():
        raise LogError(f"{path}: no such run folder (give a folder written by `mjspace run`)")
    return path


def open_hints(out_dir: Path, mcap: bool, rerun: bool) -> list[str]:
    """The commands that open, plot or replay a run folder (the end of `mjspace run`'s summary)."""
    d = str(out_dir)
    lines = []
    if rerun:
        lines.append(f"open in Rerun:    rerun {d}/run.rrd")
    if mcap:
        lines.append(f"open in Foxglove: {d}/run.mcap, layout {d}/foxglove_layout.json (Layouts > Import from file)")
    lines.append(f"figure:           mjspace plot {d}")
    if mcap:
        lines.append(f"video:            mjspace render {d}")
    lines.append(f"what it holds:    mjspace inspect {d}")
    return lines


def cmd_plot(args: argparse.Namespace) -> int:
    from ..viz.run_figure import plot_run

    print(f"wrote {plot_run(_run_dir(args.run_dir), args.out)}")
    return 0


def cmd_render(args: argparse.Namespace) -> int:
    """MP4 from MuJoCo's offscreen renderer. MUJOCO_GL must be chosen before MuJoCo loads: egl unless set."""
    if "mujoco" not in sys.modules:
        os.environ.setdefault("MUJOCO_GL", "egl")
    w, h = args.size
    if args.fps < 1 or w < 16 or h < 16 or w % 2 or h % 2:
        raise ConfigError("render", f"--fps {args.fps}, --size {w}x{h}", "fps >= 1; an even size of at least 16x16")
    from ..sim.progress import progress_bar
    from ..viz.run_video import read_states, render_run

    run_dir = _run_dir(args.run_dir)
    t, _q = read_states(run_dir / "run.mcap") if (run_dir / "run.mcap").is_file() else ([0.0], None)
    bar = progress_bar(int(float(t[-1]) * args.fps) + 1, "render", "frame", enabled=not args.quiet)
    try:
        out = render_run(run_dir, args.out, fps=args.fps, size=(w, h), progress=lambda k: bar.update(1))
    except Exception as exc:  # the GL backends raise plain errors when no display or driver is there
        if "gl" in type(exc).__module__.lower() or "GL" in str(exc) or "EGL" in str(exc):
            raise ConfigError(
                "render",
                f"MuJoCo's offscreen renderer failed with MUJOCO_GL={os.environ.get('MUJOCO_GL', '')!r}: {exc}",
                "MUJOCO_GL=egl or MUJOCO_GL=osmesa (Debian: libegl1, libosmesa6)",
            ) from exc
        raise
    finally:
        bar.close()
    print(f"wrote {out}")
    return 0


def cmd_inspect(args: argparse.Namespace) -> int:
    from ..recorders.inspect import format_report, inspect_report

    rep = inspect_report(args.path)
    print(json.dumps(rep, indent=2, default=str) if args.json else format_report(rep))
    sys.stdout.flush()  # a closed pipe (`| head -1`) shows here, inside main()'s handler
    return 0
