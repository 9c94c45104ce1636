"""Momentum-conservation validation: MuJoCo (the plant) judged against the analytical model.

Per control step the loop (and ``mjspace validate``, replaying a log) computes with
:class:`mjspace.judge.Judge`:
- P, L of the whole system from MuJoCo (``mj_subtreeVel``: P = total mass x velocity of the
  centre of mass, L about the system's centre of mass), and the same from the analytical
  model at the plant's state (base twist, joint rates and the target's own measured twist);
- the base twist predicted by Eq. 4, -H_bc^-1 H_mc thetadot (target rigid with arm 0,
  zero momentum), beside the plant's base twist, with the judge's model (target in) and
  with the controller's own;
- the weld violation.

:func:`validate_trace` turns those per-step arrays into checks; every check compares one
worst-case figure with one budget of :class:`Budgets`. The budgets are measured, not
chosen: each is the worst case over the packaged scenarios (all three controllers, full
length) times a stated margin, written to ``budgets.json`` by ``mjspace budgets --write``
(:mod:`mjspace.budgets`); the README's table shows budget, margin and measured figure.

:func:`verdict` is the one verdict of a run: PASS only if it completed, its welds held,
no fault occurred and every check passed.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Mapping
from dataclasses import asdict, dataclass, fields
from pathlib import Path

import numpy as np

from .trace import row_blocks

__all__ = [
    "Budgets",
    "Check",
    "CHECKS",
    "validate_trace",
    "format_checks",
    "verdict",
    "BUDGETS_FILE",
    "PASS",
    "FAIL",
    "NOT_APPLICABLE",
    "INTEGRATION_BUDGET",
    "checks_passed",
    "limit_checks",
    "PENETRATION_BUDGET",
    "RANGE_BUDGET",
]

PASS, FAIL = "PASS", "FAIL"
BUDGETS_FILE = Path(__file__).resolve().parent / "budgets.json"
MOVING = 1e-9  # |H_bc xdot_b| [kg m/s, N m s] below which the base is at rest and a ratio means nothing
TWIST_AT_REST = 1e-6  # [m/s, rad/s] floor of the peak base twist (a base at rest has no scale of its own)


def _measured_budgets() -> dict[str, float]:
    data = json.loads(BUDGETS_FILE.read_text())
    return {k: float(v["budget"]) for k, v in data["budgets"].items()}


_MEASURED = _measured_budgets()


@dataclass(frozen=True)
class Budgets:
    """Validation budgets (defaults: measured, from budgets.json).

    P [kg m/s] and L [N m s]: largest |P|, |L| at any step (the run starts with zero momentum,
    so this is the drift); model_vs_plant: |h_plant - h_model| relative to |H_bc xdot_b|, the
    momentum the base's twist carries (the total is zero, so it cannot be the scale);
    base_twist: max |pred - actual| relative to the peak |actual| (at least TWIST_AT_REST);
    weld_pos [m], weld_rot [rad].
    """

    P: float = _MEASURED["P"]
    L: float = _MEASURED["L"]
    model_vs_plant: float = _MEASURED["model_vs_plant"]
    base_twist: float = _MEASURED["base_twist"]
    weld_pos: float = _MEASURED["weld_pos"]
    weld_rot: float = _MEASURED["weld_rot"]

    @classmethod
    def names(cls) -> tuple[str, ...]:
        return tuple(f.name for f in fields(cls))


@dataclass
class Check:
    """One validation check: its worst value over the run against its budget."""

    key: str  # which budget (a Budgets field)
    name: str
    value: float
    budget: float
    unit: str
    passed: bool | None  # None: not applicable (see `note`)
    step: int  # control step of the worst value (-1: no data)
    time: float  # [s] simulation time of that step (NaN: no data)
    note: str = ""

    @property
    def verdict(self) -> str:
        return "n/a" if self.passed is None else (PASS if self.passed else FAIL)

    @property
    def where(self) -> str:
        return f"step {self.step} (t = {self.time:.3f} s)" if self.step >= 0 else "no data"

    def to_dict(self) -> dict:
        d = asdict(self)
        for k in ("value", "time"):
            d[k] = d[k] if math.isfinite(d[k]) else None
        return d

    def describe(self) -> str:
        """One line naming the check, the figure, the budget and the step."""
        rel = ">" if not self.passed else "<="
        line = f"{self.name}: {self.value:.3e} {self.unit} {rel} budget {self.budget:.1e} at {self.where}"
        return f"{line} ({self.note})" if self.note and self.passed is False else line


def _norm(a: np.ndarray, cols: slice) -> np.ndarray:
    return np.linalg.norm(a[:, cols], axis=1) if a.ndim == 2 and len(a) else np.zeros(0)


def _relative_momentum(r: Mapping[str, np.ndarray]) -> np.ndarray:
    hp, hm, scale = r["momentum_plant"], r["momentum_model"], r["momentum_scale"]
    rel = np.linalg.norm(hp - hm, axis=1) / np.maximum(scale, MOVING)
    return np.where(scale > MOVING, rel, 0.0)  # at rest both are ~0 and the ratio means nothing


def _relative_twist(pred_key: str) -> Callable[[Mapping[str, np.ndarray]], np.ndarray]:
    def f(r: Mapping[str, np.ndarray]) -> np.ndarray:
        return np.linalg.norm(r["base_twist"] - r[pred_key], axis=1) / max(float(r[TWIST_PEAK]), TWIST_AT_REST)

    return f


TWIST_PEAK = "base_twist_peak"  # beside each block of rows: the whole run's peak |base twist| [m/s, rad/s mixed]


def _twist_peak(rows: Mapping[str, np.ndarray | list]) -> float:
    """The run's peak |base twist|, over blocks of rows (0 with no rows)."""
    blocks = row_blocks(rows, ["base_twist"])
    peaks = [np.max(np.linalg.norm(np.asarray(b["base_twist"], float), axis=1)) for b in blocks]
    return float(np.max(peaks)) if peaks else 0.0  # np.max keeps a NaN, as on the whole column


# (key, name, unit, per-step figure of one block of trace rows (and TWIST_PEAK), rows it needs)
CHECKS: tuple[tuple[str, str, str, Callable[[Mapping[str, np.ndarray]], np.ndarray], tuple[str, ...]], ...] = (
    (
        "P",
        "linear momentum |P| (plant)",
        "kg m/s",
        lambda r: _norm(r["momentum_plant"], slice(0, 3)),
        ("momentum_plant",),
    ),
    (
        "L",
        "angular momentum |L| about the COM (plant)",
        "N m s",
        lambda r: _norm(r["momentum_plant"], slice(3, 6)),
        ("momentum_plant",),
    ),
    (
        "model_vs_plant",
        "model vs plant momentum (relative to |H_bc xdot_b|)",
        "-",
        _relative_momentum,
        ("momentum_plant", "momentum_model", "momentum_scale"),
    ),
    (
        "base_twist",
        "predicted base twist (relative to its peak)",
        "-",
        _relative_twist("base_twist_pred"),
        ("base_twist", "base_twist_pred"),
    ),
    # The same prediction with the controller's own momentum model: it differs from the
    # line above only when the controller's model leaves the target out.
    (
        "base_twist",
        "controller model's predicted base twist (relative to peak)",
        "-",
        _relative_twist("base_twist_pred_controller"),
        ("base_twist", "base_twist_pred_controller"),
    ),
    ("weld_pos", "weld violation, position", "m", lambda r: r["weld_err_pos"], ("weld_err_pos",)),
    ("weld_rot", "weld violation, rotation", "rad", lambda r: r["weld_err_rot"], ("weld_err_rot",)),
)


def _worst(x: np.ndarray) -> tuple[float, int]:
    """Largest value and its index; NaN anywhere is the worst (a check never passes on NaN)."""
    if x.size == 0:
        return float("nan"), -1
    bad = np.flatnonzero(~np.isfinite(x))
    if bad.size:
        return float("nan"), int(bad[0])
    i = int(np.argmax(x))
    return float(x[i]), i


# Issue 15's limits: stated budgets (not measured: a packaged run that does not ask its controller
# to keep them may well cross them: the paper's circle drives a link 0.45 m into the base). A run
# is judged on the limits its controller keeps (the piece in controller.pieces); every run reports
# the figures in summary.json ("clearance", "joint_ranges") and its step records.
PENETRATION_BUDGET = 1e-3  # [m] deepest overlap of a checked geometry pair (MuJoCo's distance is exact to ~1e-9 m)
RANGE_BUDGET = 1e-3  # [rad] farthest any joint goes outside its range
LIMIT_CHECKS = (  # (key, name, unit, trace column, the piece that keeps it)
    ("penetration", "penetration of a checked geometry pair", "m", "clearance_min", "collision_avoidance"),
    ("joint_range", "joint outside its range", "rad", "joint_range_margin", "joint_limits"),
)


def limit_checks(r: Mapping[str, np.ndarray | list], judged: tuple[str, ...] = ()) -> list[Check]:
    """The limits' checks from the trace's smallest pair distance [m] and joint-range margin [rad]:
    the worst overlap / range excess (the negated smallest distance / margin: negative while every
    pair is apart, every joint inside) against its budget, for each limit whose piece is in `judged`
    (the run's pieces). A run that does not keep a limit reports its figure in the summary only."""
    t = np.asarray(r["time"], dtype=float) if "time" in r else np.zeros(0)
    out = []
    for key, name, unit, column, piece in LIMIT_CHECKS:
        if column not in r or piece not in judged:
            continue
        x = np.asarray(r[column], dtype=float).reshape(len(t), -1) if len(t) else np.zeros((0, 1))
        excess = -x.min(axis=1) if x.shape[1] else np.full(len(t), -np.inf)
        v, i = _worst(np.where(np.isneginf(excess), -np.finfo(float).max, excess))  # no range: no excess
        b = PENETRATION_BUDGET if key == "penetration" else RANGE_BUDGET
        out.append(Check(key, name, v, b, unit, bool(v <= b), i, float(t[i]) if i >= 0 else math.nan))
    return out


NOT_APPLICABLE = "not applicable: kinematic plant, momentum zero by construction"
INTEGRATION_BUDGET = 1e-8  # [rad] kinematic plant: summed step-doubling estimate of the base-attitude error


def checks_passed(checks: list[Check]) -> bool:
    """Every applicable check passed (and there is at least one)."""
    judged = [c for c in checks if c.passed is not None]
    return bool(judged) and all(c.passed for c in judged)


def _kinematic_checks(r: Mapping[str, np.ndarray], budgets: Budgets) -> list[Check]:
    """A kinematic-plant run: momentum, model-vs-plant and base twist hold by construction, there are
    no welds; what can fail is the integration (summed step-doubling estimate)."""
    err = np.asarray(r["integration_error"], dtype=float)
    total = float(np.sum(err))
    _, i = _worst(err)
    t = r.get("time", np.zeros(0))
    checks = []
    for key, name, unit, _, _ in CHECKS:
        note = (
            NOT_APPLICABLE
            if key not in ("weld_pos", "weld_rot")
            else ("not applicable: kinematic plant, no welds (closure error in the summary)")
        )
        checks.append(Check(key, name, math.nan, float(getattr(budgets, key)), unit, None, -1, math.nan, note))
    checks.append(
        Check(
            "integration",
            "base attitude integration error (step doubling, summed)",
            total,
            INTEGRATION_BUDGET,
            "rad",
            bool(total <= INTEGRATION_BUDGET),
            i,
            float(t[i]) if 0 <= i < len(t) else math.nan,
        )
    )
    return checks


def validate_trace(
    rows: Mapping[str, np.ndarray | list], budgets: Budgets | None = None, judged: tuple[str, ...] = ()
) -> list[Check]:
    """Pass/fail checks from a run's per-step arrays (Trace.rows, a timeseries.npz, a replayed log).

    rows: per-control-step arrays named as in :class:`mjspace.loop.Trace`; `time` [s] gives
    each worst step its time. A check with no data, or NaN in its data, fails. Only the
    columns a check needs are read, one check at a time (a streamed Trace assembles each
    column it is asked for: an hour's trace held whole would be about 490 MB). judged: the
    run's controller pieces (which limits' checks are judged, :func:`limit_checks`).
    """
    budgets = Budgets() if budgets is None else budgets
    col = lambda k: np.asarray(rows[k], dtype=float)  # noqa: E731
    t = col("time") if "time" in rows else np.zeros(0)
    if "integration_error" in rows:  # the kinematic plant's row
        kin = _kinematic_checks({"time": t, "integration_error": col("integration_error")}, budgets)
        return kin + limit_checks(rows, judged)
    checks = []
    peak = _twist_peak(rows) if "base_twist" in rows else 0.0
    for key, name, unit, figure, needs in CHECKS:
        if not all(n in rows for n in needs):
            continue
        v, i = _worst(_per_step(rows, figure, needs, peak))
        b = float(getattr(budgets, key))
        passed = bool(v <= b)
        note = _drift_hint(rows) if key in ("P", "L") and not passed else ""
        checks.append(Check(key, name, v, b, unit, passed, i, float(t[i]) if 0 <= i < len(t) else math.nan, note))
    return checks + limit_checks(rows, judged)


def _per_step(
    rows: Mapping[str, np.ndarray | list], figure: Callable, needs: tuple[str, ...], peak: float
) -> np.ndarray:
    """A check's per-step figure, computed one block of rows at a time (row by row the same
    arithmetic as on whole columns: tests/sim/test_trace.py), so only the figure (8 bytes a step)
    is whole."""
    parts = [
        np.asarray(figure({**{n: np.asarray(b[n], dtype=float) for n in needs}, TWIST_PEAK: peak}), dtype=float)
        for b in row_blocks(rows, needs)
    ]
    return np.concatenate(parts) if parts else np.zeros(0)


def _drift_hint(rows: Mapping[str, np.ndarray | list]) -> str:
    """Why a drift check may fail without any external force: the budgets are measured at the
    packaged runs' rates (at most 0.5 rad/s), and RK4's drift grows with the joint rates."""
    if "command" not in rows:
        return ""
    peaks = []
    for b in row_blocks(rows, ["command"]):
        cmd = np.asarray(b["command"], dtype=float)
        if cmd.size and not np.all(np.isfinite(cmd)):
            return ""
        peaks.append(np.max(np.abs(cmd)) if cmd.size else 0.0)
    if not peaks:
        return ""
    return (
        f"largest commanded joint rate {float(np.max(peaks)):.2g} rad/s; without an external force the "
        "drift is the integrator's, which falls at order 4 with a smaller plant.timestep"
    )


def verdict(ended: str, torn: bool, fault: str | None, checks: list[Check]) -> tuple[str, list[str]]:
    """The one verdict of a run and, when it is FAIL, every reason.

    ended: "completed" | "fault" | "interrupted" | "error" | "incomplete"; torn: a weld
    exceeded its tear bound; fault: the fault's cause, if any; checks: validate_trace's.
    """
    failed = []
    if ended != "completed":
        failed.append(f"not completed (ended: {ended})")
    if torn:
        failed.append("welds torn")
    if fault:
        failed.append(f"fault: {fault}")
    if not checks:
        failed.append("no validation checks (no steps recorded)")
    failed += [c.describe() for c in checks if c.passed is False]
    return (PASS if not failed else FAIL), failed


def format_checks(checks: list[Check]) -> str:
    w = max([len(c.name) for c in checks] + [5])
    lines = [f"{'check':<{w}}  {'value':>11}  {'budget':>9}  unit     verdict  worst at"]
    for c in checks:
        value = f"{c.value:11.3e}" if c.passed is not None else f"{'-':>11}"
        where = c.note if c.passed is None else c.where
        lines.append(f"{c.name:<{w}}  {value}  {c.budget:9.1e}  {c.unit:<7}  {c.verdict:<7}  {where}")
    return "\n".join(lines)
