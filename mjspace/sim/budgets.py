"""Validation budgets from measurement: ``mjspace budgets [--write]``.

Every budget of :class:`mjspace.validation.Budgets` is the worst value its check takes over
the packaged scenarios as they ship (circle, sine, self-motion with their QP, full length,
default plant) times a stated margin, rounded up to two significant digits. ``--controllers
qp,pi,gp`` measures the baselines too, for information: at the 10-35 rad/s they command on
the circle and the sine the plant's drift is 440 to 28,000 times the QP's, and those runs
FAIL the drift budgets (README "Validation"). ``--write`` stores the result in
``mjspace/sim/budgets.json``, which the validation reads; a change to the plant (integrator,
step, welds) is followed by a re-measurement, never by editing numbers by hand.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor
from datetime import UTC, datetime
from pathlib import Path

__all__ = ["MARGINS", "SCENARIOS", "CONTROLLERS", "measure_run", "measure", "main"]

SCENARIOS = ("circle", "sine", "self_motion")
CONTROLLERS = ("qp",)  # as packaged
# Margin over the measured worst case, per budget. The linear momentum's drift is RK4's
# truncation error at the plant's 0.5 ms step (order 4: tests/sim/test_validation.py), not
# noise, so it is the same on every machine up to round-off: 5x, which keeps a linear
# impulse of 1e-7 N s on the base (issue 11) above the budget. The angular momentum drifts
# with the joint rates and the target's attitude motion, which differ more between
# scenarios: 100x. The model-vs-plant agreement is round-off (5e-15 relative), which the
# state's conditioning scales: 100x. The base-twist prediction and the weld violation follow
# the weld's softness and move less between runs: 10x.
MARGINS = {"P": 5.0, "L": 100.0, "model_vs_plant": 100.0, "base_twist": 10.0, "weld_pos": 10.0, "weld_rot": 10.0}


def _round_up(x: float, digits: int = 2) -> float:
    """x rounded up to `digits` significant digits (a budget never sits below margin x measured)."""
    if not (x > 0 and math.isfinite(x)):
        return x
    e = math.floor(math.log10(x)) - digits + 1
    return float(f"{math.ceil(round(x / 10**e, 9)) * 10**e:.{digits}g}")


def measure_run(scenario: str, controller: str, duration: float | None = None) -> dict:
    """The worst value of every check over one run: {budget key: {value, check, step}}."""
    import tempfile

    from ..scenario.toml_io import load_scenario, with_overrides
    from .runner import execute
    from .validation import validate_trace

    over: dict[str, object] = {"controller.method": controller}
    if duration is not None:
        over["trajectory.duration"] = duration
    sc = with_overrides(load_scenario(scenario), **over)
    with tempfile.TemporaryDirectory() as tmp:
        out = execute(sc, Path(tmp) / "run", mcap=False, rerun=False)
    worst: dict = {"ended": out.summary["ended"]}
    for c in validate_trace(out.result.trace.rows):
        if c.key not in worst or not (c.value <= worst[c.key]["value"]):
            worst[c.key] = {"value": c.value, "check": c.name, "step": c.step}
    return worst


def measure(
    scenarios: tuple[str, ...] = SCENARIOS,
    controllers: tuple[str, ...] = CONTROLLERS,
    duration: float | None = None,
    jobs: int = 1,
    say: Callable[[str], None] | None = None,
) -> dict:
    """Measure every (scenario, controller) and derive the budgets (see the module docstring)."""
    pairs = [(s, c) for s in scenarios for c in controllers]
    with ProcessPoolExecutor(max_workers=jobs) as pool:
        futures = {p: pool.submit(measure_run, p[0], p[1], duration) for p in pairs}
        runs = {}
        for p, f in futures.items():
            runs[f"{p[0]}-{p[1]}"] = f.result()
            if say:
                say(f"{p[0]} / {p[1]}: ended {runs[f'{p[0]}-{p[1]}']['ended']}")
    budgets = {}
    for key, margin in MARGINS.items():
        name, (worst_run, w) = key, max(((r, v[key]) for r, v in runs.items() if key in v), key=lambda x: x[1]["value"])
        budgets[name] = {
            "budget": _round_up(margin * w["value"]),
            "margin": margin,
            "measured": w["value"],
            "measured_on": worst_run,
            "check": w["check"],
            "step": w["step"],
        }
    from .summary import package_versions

    return {
        "note": "written by `mjspace budgets --write` (mjspace/budgets.py); do not edit by hand",
        "measured_at": datetime.now(UTC).strftime("%Y-%m-%dT%H:%M:%SZ"),
        "duration": duration,
        "versions": package_versions(),
        "budgets": budgets,
        "runs": runs,
    }


def _table(result: dict) -> str:
    lines = ["| budget | value | margin | measured | worst run |", "| --- | --- | --- | --- | --- |"]
    for k, b in result["budgets"].items():
        lines.append(f"| {k} | {b['budget']:.2g} | {b['margin']:g}x | {b['measured']:.2g} | {b['measured_on']} |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="mjspace budgets", description=__doc__.split("\n\n")[0])
    p.add_argument("--write", action="store_true", help="store the budgets in mjspace/sim/budgets.json")
    p.add_argument("--duration", type=float, default=None, help="[s] shorten every run (a trial, never --write)")
    p.add_argument("--jobs", type=int, default=1, help="runs in parallel")
    p.add_argument("--controllers", default=",".join(CONTROLLERS), help="comma-separated (default: qp, as packaged)")
    p.add_argument("--json", action="store_true", help="print the result as JSON")
    args = p.parse_args(argv)
    controllers = tuple(c.strip() for c in args.controllers.split(",") if c.strip())
    if args.write and (args.duration is not None or controllers != CONTROLLERS):
        p.error("--write measures the packaged scenarios as they ship: drop --duration and --controllers")
    from .validation import BUDGETS_FILE

    result = measure(
        controllers=controllers,
        duration=args.duration,
        jobs=max(1, args.jobs),
        say=lambda m: print(f"... {m}", file=sys.stderr, flush=True),
    )
    print(json.dumps(result, indent=2) if args.json else _table(result))
    if args.write:
        BUDGETS_FILE.write_text(json.dumps(result, indent=2) + "\n")
        print(f"wrote {BUDGETS_FILE}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
