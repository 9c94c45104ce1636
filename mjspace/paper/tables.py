"""The report's other tables, pure functions of the summaries: the ablation (each reading against
each claim it can move), one row per run, and the markdown rendering of any table."""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass

from ..sim.validation import FAIL, PASS
from .experiments import READINGS, Reading
from .summaries import (
    ended_early,
    extra,
    fmt,
    get,
    is_ok,
    norm_final,
    norm_mean,
    passed,
    pct,
    reasons,
    run_key,
    tag,
    window_means,
)

__all__ = ["ablation_table", "runs_table", "markdown_table"]


@dataclass(frozen=True)
class _Runs:
    """The ablation's view of the summaries: one run by reading, scenario and method."""

    summaries: Mapping[str, Mapping]
    extras: Mapping[str, Mapping] | None
    traces: Mapping | None

    def run(self, r: str, sc: str, m: str) -> Mapping | None:
        return self.summaries.get(run_key(r, sc, m))

    def status(self, r: str, sc: str, m: str) -> str:
        return tag(self.run(r, sc, m))

    def keys_of(self, r: str) -> list[str]:
        return [k for k in self.summaries if k.startswith(r + "-")]


def _gain(ab: _Runs, r: str) -> str:
    v = norm_final(ab.run(r, "self_motion", "qp"), "mw")
    return ("n/a" if v is None else pct(v - 1, 2)) + ab.status(r, "self_motion", "qp")


def _qp_vs_pi(ab: _Runs, r: str, sc: str) -> str:
    q, p = norm_mean(ab.run(r, sc, "qp"), "ms"), norm_mean(ab.run(r, sc, "pi"), "ms")
    win = ""
    if ended_early(ab.run(r, sc, "qp")) or ended_early(ab.run(r, sc, "pi")):
        t_win, wm = window_means(ab.traces, [run_key(r, sc, "qp"), run_key(r, sc, "pi")], "ms")
        if t_win is not None:
            q, p, win = wm[run_key(r, sc, "qp")], wm[run_key(r, sc, "pi")], f" over the first {t_win:.2f} s"
    if q is None or p is None:
        return "n/a" + ab.status(r, sc, "qp") + ab.status(r, sc, "pi")
    return (
        f"{q - p:+.4f}{win} ({'QP higher' if q > p else 'QP not higher'})"
        + ab.status(r, sc, "qp")
        + ab.status(r, sc, "pi")
    )


def _feasibility(ab: _Runs, r: str, sc: str) -> str:
    s = ab.run(r, sc, "qp")
    n, steps = get(s, "solver", "relaxed_steps"), get(s, "steps")
    mx = get(s, "joint_rates", "max_commanded")
    if n is None:
        return "n/a" + ab.status(r, sc, "qp")
    frac = extra(ab.extras, run_key(r, sc, "qp"), "relaxed_fraction")
    frac = frac if frac is not None else (n / steps if steps else None)
    share = fmt(None if frac is None else 100 * frac, ".1f")
    return f"{n} relaxed ({share} %), max {fmt(mx, '.3f')} rad/s" + ab.status(r, sc, "qp")


def _infeasible(ab: _Runs, r: str, sc: str) -> str:
    k = run_key(r, sc, "qp")
    fr, r0 = extra(ab.extras, k, "infeasible_fraction"), extra(ab.extras, k, "min_max_rate_initial")
    if fr is None:
        return "n/a" + ab.status(r, sc, "qp")
    return f"{fr:.0%} of states; needs {fmt(r0, '.3f')} rad/s at t = 0" + ab.status(r, sc, "qp")


def _pi_max_rate(ab: _Runs, r: str, sc: str) -> str:
    return f"{fmt(get(ab.run(r, sc, 'pi'), 'joint_rates', 'max_commanded'), '.3f')} rad/s" + ab.status(r, sc, "pi")


def _max_error(ab: _Runs, r: str, sc: str) -> str:
    e = [get(ab.run(r, sc, m), "tracking", "position_m", "max") for m in ("pi", "qp")]
    return (
        "pi "
        + fmt(None if e[0] is None else 1e3 * e[0], ".3g")
        + " mm, qp "
        + fmt(None if e[1] is None else 1e3 * e[1], ".3g")
        + " mm"
    )


def _verdicts(ab: _Runs, r: str) -> str:
    ks = ab.keys_of(r)
    ok = sum(is_ok(ab.summaries[k]) for k in ks)
    val = sum(bool(get(ab.summaries[k], "validation", "passed")) for k in ks)
    return f"{ok}/{len(ks)} {PASS}, {val}/{len(ks)} momentum validation {PASS}"


def _base_twist_error(ab: _Runs, r: str, which: str) -> str:
    v = [extra(ab.extras, k, which) for k in ab.keys_of(r)]
    v = [x for x in v if x is not None]
    return "n/a" if not v else f"max {max(v):.3g} (budget 0.01)"


# row label -> (cell function, its arguments after the reading)
ABLATION_ROWS: tuple[tuple[str, Callable[..., str], tuple], ...] = (
    ("self-motion gain of m^w (paper +76.76 %)", _gain, ()),
    ("circle: QP - pi, time-mean m^s/m^s(0)", _qp_vs_pi, ("circle",)),
    ("sine: QP - pi, time-mean m^s/m^s(0)", _qp_vs_pi, ("sine",)),
    ("circle: QP feasibility at 0.5 rad/s", _feasibility, ("circle",)),
    ("sine: QP feasibility at 0.5 rad/s", _feasibility, ("sine",)),
    ("circle: task infeasible at 0.5 rad/s along the QP's path", _infeasible, ("circle",)),
    ("sine: task infeasible at 0.5 rad/s along the QP's path", _infeasible, ("sine",)),
    ("circle: pi max commanded rate", _pi_max_rate, ("circle",)),
    ("sine: pi max commanded rate", _pi_max_rate, ("sine",)),
    ("circle: max position error", _max_error, ("circle",)),
    ("sine: max position error", _max_error, ("sine",)),
    ("runs PASS / momentum validation PASS", _verdicts, ()),
    ("base twist: judge (target in) vs plant, relative", _base_twist_error, ("base_twist_err_judge",)),
    ("base twist: controller's own model vs plant, relative", _base_twist_error, ("base_twist_err_controller_model",)),
)


def ablation_table(
    summaries: Mapping[str, Mapping],
    extras: Mapping[str, Mapping] | None = None,
    readings: tuple[Reading, ...] = READINGS,
    traces: Mapping | None = None,
) -> list[dict]:
    """Each reading against each claim it can move: rows {claim, <reading name>: cell, ...}.
    `traces` as in claims.claims_table (common-window comparison when a run stopped early)."""
    ab = _Runs(summaries, extras, traces)

    def cell(reading: str, fn: Callable[..., str], args: tuple) -> str:
        try:
            return fn(ab, reading, *args)
        except (TypeError, KeyError, ZeroDivisionError):
            return "n/a"

    return [{"claim": c, **{r.name: cell(r.name, fn, args) for r in readings}} for c, fn, args in ABLATION_ROWS]


def runs_table(
    summaries: Mapping[str, Mapping],
    extras: Mapping[str, Mapping] | None = None,
    walls: Mapping[str, float | None] | None = None,
) -> list[dict]:
    """One row per run: how it ended, its verdict (PASS, or FAIL: why), the momentum-validation
    verdict and which checks failed."""
    rows = []
    for key, s in summaries.items():
        checks = get(s, "validation", "checks", default=[]) or []
        failed = [
            f"{c['name']} ({fmt(c.get('value'), '.2g')} > {fmt(c.get('budget'), '.0e')})"
            for c in checks
            if not c.get("passed")
        ]
        stop = s.get("stopped_at") or {}
        rows.append(
            {
                "run": key,
                "ended": str(s.get("ended"))
                + (f" at t = {stop['time']:.3f} s" if stop.get("time") is not None else ""),
                "verdict": PASS if passed(s) else f"{FAIL}: {reasons(s)}",
                "validation": (
                    PASS if get(s, "validation", "passed") else ("FAIL: " + "; ".join(failed) if failed else "n/a")
                ),
                "base twist err (judge / controller model)": (
                    f"{fmt(extra(extras, key, 'base_twist_err_judge'), '.2g')} / "
                    f"{fmt(extra(extras, key, 'base_twist_err_controller_model'), '.2g')}"
                ),
                "max err [mm]": fmt(
                    None
                    if get(s, "tracking", "position_m", "max") is None
                    else 1e3 * get(s, "tracking", "position_m", "max"),
                    ".3g",
                ),
                "max rate [rad/s]": fmt(get(s, "joint_rates", "max_commanded"), ".3f"),
                "relaxed / fallback steps": (
                    f"{get(s, 'solver', 'relaxed_steps')} / {get(s, 'solver', 'status_counts', 'fallback', default=0)}"
                    if get(s, "solver", "relaxed_steps") is not None
                    else "n/a"
                ),
                "infeasible at limit": fmt(
                    None
                    if extra(extras, key, "infeasible_fraction") is None
                    else 100 * extra(extras, key, "infeasible_fraction"),
                    ".0f",
                )
                + " %",
                "wall [s]": fmt((walls or {}).get(key), ".1f"),
            }
        )
    return rows


def markdown_table(rows: list[dict], columns: list[str] | None = None) -> str:
    if not rows:
        return "(none)\n"
    columns = columns or list(rows[0])
    esc = lambda v: str(v).replace("|", "\\|").replace("\n", " ")  # noqa: E731
    out = ["| " + " | ".join(columns) + " |", "| " + " | ".join("---" for _ in columns) + " |"]
    out += ["| " + " | ".join(esc(r.get(c, "")) for c in columns) + " |" for r in rows]
    return "\n".join(out) + "\n"
