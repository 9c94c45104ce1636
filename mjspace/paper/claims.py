"""The paper's claims as data: each claim is one function of the run summaries that returns
what we measured and its verdict; its rule is its docstring's first paragraph.

A claim function takes the :class:`Evidence` of one reading (the summaries, the extras of
report_extra.json, the Fig. 3 sweep, optionally the traces) and returns a :class:`Verdict`
(``agree``: yes | partly | no | undecided, with " (run FAIL)" and the like appended when
a run behind it FAILs: the run's verdict, the word `mjspace run` prints). :data:`CLAIMS` lists
them in the report's order; the report renders ``claims_table`` (one row per verdict). Nothing
is run here.
"""

from __future__ import annotations

import inspect
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..control.pieces.rate_limit import beyond_limit
from ..sim.summary import ACTUAL_MARGIN
from .summaries import (
    alpha_runs,
    ended_early,
    extra,
    fmt,
    get,
    is_ok,
    norm_final,
    norm_mean,
    pct,
    run_key,
    why_not,
    window_means,
)

__all__ = [
    "Evidence",
    "Verdict",
    "Claim",
    "CLAIMS",
    "RULES",
    "rules_preamble",
    "claims_table",
    "rule_of",
    "PAPER_SELF_MOTION_GAIN",
    "METHODS",
]

PAPER_SELF_MOTION_GAIN = 0.7676  # Sec. 4.1: "m^w ... is increased by 76.76%"
RATE_LIMIT = 0.5  # [rad/s] Sec. 4.2
METHODS = ("pi", "gp", "qp")  # scenario.names.METHODS in the paper's table order
BASELINES = ("pi", "gp")
# The numbers the rules name (a test checks each docstring states them).
GAIN_FACTOR = 1.5  # self-motion gain agrees within a factor 1.5 of 76.76 %
ALPHA_SPREAD = 0.10  # "little influence": spread of the time-mean normalized m^s over alpha > 0 <= 10 % of alpha = 35's
TRACK_TOL = 0.01  # [m] "tracks": max target position error <= 1 cm over the run
SINGULAR_TOL = 0.05  # Fig. 3 "falls to zero": index at the last reachable stretch <= 5 % of its maximum


@dataclass(frozen=True)
class Evidence:
    """What the claims are judged on: the summaries of one reading and what goes with them.

    summaries: run key (experiments.plan) -> summary.json dict; extras: run key ->
    report_extra.json "extra" dict (relaxed and infeasible fractions, the index's end trend);
    sweep: the Fig. 3 sweep ({"ok", "data"} or {"ok": False, "error"}); traces: run key ->
    time series, used to compare time-means over the window every run covers when one
    stopped early.
    """

    summaries: Mapping[str, Mapping]
    extras: Mapping[str, Mapping] | None = None
    sweep: Mapping | None = None
    reading: str = "baseline"
    traces: Mapping | None = None

    def key(self, scenario: str, method: str, suffix: str = "") -> str:
        return run_key(self.reading, scenario, method, suffix)

    def run(self, scenario: str, method: str, suffix: str = "") -> Mapping | None:
        return self.summaries.get(self.key(scenario, method, suffix))

    def extra(self, scenario: str, method: str, name: str) -> Any:
        return extra(self.extras, self.key(scenario, method), name)

    def failing(self, scenario: str, methods: tuple[str, ...] = METHODS) -> list[str]:
        """Why each run of `methods` on `scenario` FAILs (none: all PASS)."""
        runs = {m: self.run(scenario, m) for m in methods}
        return [why_not(self.key(scenario, m), s) for m, s in runs.items() if not is_ok(s)]


@dataclass
class Verdict:
    """One claim against our runs: what we measured (`ours`, and `numbers` as data), whether it agrees, why."""

    id: str
    claim: str
    figure: str
    rule: str
    ours: str = ""
    agree: str = "undecided"
    why: str = ""
    numbers: dict[str, Any] = field(default_factory=dict)

    def row(self) -> dict[str, str]:
        """The claims-table row."""
        return {
            "id": self.id,
            "claim": self.claim,
            "figure": self.figure,
            "rule": self.rule,
            "ours": self.ours,
            "agree": self.agree,
            "why": self.why,
        }


def rule_of(fn: Callable) -> str:
    """A claim function's rule: the first paragraph of its docstring, on one line."""
    return " ".join((inspect.getdoc(fn) or "").split("\n\n")[0].split())


# --------------------------------------------------------------------------------------
# the claims
# --------------------------------------------------------------------------------------


def stretch_to_singularity(ev: Evidence) -> Verdict:
    """yes if both m^w and m^s at the last reachable stretch are <= 5% of their maximum and the
    maximum lies inside the sweep"""
    v = Verdict(
        "fig3",
        "m^w and m^s fall to zero as the arms stretch to the singular configuration",
        "Fig. 3 (fig3_stretch.png)",
        rule_of(stretch_to_singularity),
    )
    data = get(ev.sweep, "data") if get(ev.sweep, "ok") else None
    if data is None:
        v.ours = "sweep failed"
        v.why = (str(get(ev.sweep, "error", default="not run")).strip().splitlines() or ["not run"])[-1]
        return v
    c = data["continuation"]
    mw, ms, x = np.asarray(c["mw"]), np.asarray(c["ms"]), np.asarray(c["x"])
    lw, ls = mw[-1] / mw.max(), ms[-1] / ms.max()
    mnw = np.asarray(data["min_norm"]["mw"])
    interior = mw.argmax() < len(mw) - 1 and ms.argmax() < len(ms) - 1
    v.numbers = {"mw_end_over_max": float(lw), "ms_end_over_max": float(ls), "reach_x": float(x[-1])}
    v.ours = (
        f"continuation from x = {x[0]:.2f} m to its reach limit x = {x[-1]:.4f} m: m^w/max = {lw:.2g}, "
        f"m^s/max = {ls:.2g} there (maxima at x = {x[mw.argmax()]:.2f}, {x[ms.argmax()]:.2f} m); "
        f"min-norm grasps reach x = {data['reach_limit']['last_reachable']:.4f} m "
        f"(m^w/max = {mnw[-1] / mnw.max():.2g})"
    )
    ok = lw <= SINGULAR_TOL and ls <= SINGULAR_TOL and interior
    v.agree = "yes" if ok else "no"
    v.why = "" if ok else "the index does not fall to zero at the last reachable point"
    return v


def self_motion_gain(ev: Evidence) -> Verdict:
    """yes if our gain is within a factor 1.5 of +76.76 %; partly if positive but outside; no if <= 0"""
    v = Verdict(
        "self_motion",
        "self-motion raises m^w by 76.76 % over the min-norm initial configuration",
        "Fig. 4 (fig4_self_motion.png)",
        rule_of(self_motion_gain),
    )
    key, s = ev.key("self_motion", "qp"), ev.run("self_motion", "qp")
    foi = norm_final(s, "mw")
    if foi is None:
        v.ours, v.why = "no result", why_not(key, s) or "no m^w in the summary"
        return v
    gain = foi - 1.0
    trend = ev.extra("self_motion", "qp", "index_trend_end_per_s")
    v.numbers = {"gain": gain, "ratio_to_paper": gain / PAPER_SELF_MOTION_GAIN, "trend_end_per_s": trend}
    v.ours = (
        f"{pct(gain, 2)} after {fmt(get(s, 'parameters', 'trajectory', 'duration'), 'g')} s "
        f"(alpha = {fmt(get(s, 'parameters', 'controller', 'alpha'), 'g')}"
        f", grad log m^w: {get(s, 'parameters', 'controller', 'normalize_gradient')}); "
        f"m^w/m^w(0) still changing at {fmt(trend, '.3g')} /s at the end"
    )
    if gain <= 0:
        agree = "no"
    elif PAPER_SELF_MOTION_GAIN / GAIN_FACTOR <= gain <= PAPER_SELF_MOTION_GAIN * GAIN_FACTOR:
        agree = "yes"
    else:
        agree = "partly"
    why = []
    if agree != "yes":
        why.append(f"ratio ours/paper = {gain / PAPER_SELF_MOTION_GAIN:.3g}")
        if trend is not None and trend > 1e-3:
            why.append(
                "m^w was still rising when the run ended (the gain depends on duration and alpha, "
                "which the paper does not give)"
            )
    if not is_ok(s):
        why.append(why_not(key, s))
    v.agree, v.why = (agree if is_ok(s) else f"{agree} (run FAIL)"), "; ".join(why)
    return v


def alpha_influence(ev: Evidence) -> Verdict:
    """yes if the time-mean of m^s/m^s(0) varies by <= 10% (of alpha = 35's) over the alphas > 0;
    no otherwise"""
    v = Verdict(
        "alpha",
        "within an appropriate range alpha has little influence on m^s (circle)",
        "Fig. 5 (fig5_alpha.png)",
        rule_of(alpha_influence),
    )
    runs = alpha_runs(ev.summaries, ev.reading)
    vals = [(a, norm_mean(ev.summaries[k], "ms"), k) for a, k in runs]
    t_win = None
    if any(ended_early(ev.summaries[k]) for _, k in runs):
        t_win, wm = window_means(ev.traces, [k for _, k in runs], "ms")
        if t_win is not None:
            vals = [(a, wm[k], k) for a, _, k in vals]
    bad = [why_not(k, ev.summaries[k]) for _, _, k in vals if not is_ok(ev.summaries[k])]
    pos = [(a, m) for a, m, _ in vals if a > 0 and m is not None]
    ref = next((m for a, m, _ in vals if a == 35.0), None)
    v.ours = (
        ", ".join(f"alpha {a:g}: {fmt(m, '.4f')}" for a, m, _ in vals)
        + " (time-mean of m^s/m^s(0)"
        + (f" over the first {t_win:.2f} s, which every run covers)" if t_win is not None else ")")
    )
    if len(pos) < 2 or not ref:
        v.why = "fewer than two alphas > 0 with results" + ("; " + "; ".join(bad) if bad else "")
        return v
    spread = (max(m for _, m in pos) - min(m for _, m in pos)) / ref
    a0 = next((m for a, m, _ in vals if a == 0.0), None)
    v.numbers = {"spread": spread, "alpha35_over_alpha0": None if a0 is None else ref / a0}
    v.ours += f"; spread over alpha > 0 = {spread:.1%} of alpha 35's"
    if a0 is not None:
        v.ours += f"; alpha 35 vs alpha 0: {pct(ref / a0 - 1, 2)}"
    agree = "yes" if spread <= ALPHA_SPREAD else "no"
    why = [] if agree == "yes" else [f"spread {spread:.1%} > {ALPHA_SPREAD:.0%}"]
    if a0 is not None and abs(ref / a0 - 1) < 0.01:
        why.append(
            "alpha = 0 gives nearly the same m^s: the gradient term barely acts, so 'little influence' holds trivially"
        )
    if bad:
        agree += " (some runs FAIL)"
        why += bad
    v.agree, v.why = agree, "; ".join(why)
    return v


def joint_rates(ev: Evidence, scenario: str, figure: str) -> Verdict:
    """yes if the QP commands no rate beyond 0.5 rad/s while pi and gp both command beyond it;
    partly if the QP stays within but only one of pi, gp exceeds (the plant's actual rates are
    reported beside)"""
    sc = scenario
    v = Verdict(
        f"rates_{sc}", f"{sc}: the QP keeps |thetadot| <= 0.5 rad/s; pi and gp exceed it", figure, rule_of(joint_rates)
    )
    mx = {m: get(ev.run(sc, m), "joint_rates", "max_commanded") for m in METHODS}
    act = {m: get(ev.run(sc, m), "joint_rates", "max_actual") for m in METHODS}
    qp = ev.run(sc, "qp")
    nrel, inf_q = get(qp, "solver", "relaxed_steps"), ev.extra(sc, "qp", "infeasible_fraction")
    v.numbers = {"max_commanded": mx, "max_actual": act, "relaxed_steps": nrel, "infeasible_fraction": inf_q}
    v.ours = _rates_text(ev, sc, mx, act)
    if any(mx[m] is None for m in METHODS):
        v.why = "; ".join(why_not(ev.key(sc, m), ev.run(sc, m)) for m in METHODS if mx[m] is None)
        return v
    lim = get(qp, "joint_rates", "limit", default=RATE_LIMIT)
    qp_in = get(qp, "joint_rates", "commanded_limit_violations") == 0
    exceed = [m for m in BASELINES if beyond_limit(mx[m], lim)]
    agree = "yes" if qp_in and len(exceed) == 2 else ("partly" if qp_in and exceed else "no")
    why = [] if qp_in else [f"the QP commands rates beyond {lim} rad/s"]
    why += [f"{m} stays within {lim} rad/s (max {mx[m]:.3f}) on this trajectory" for m in BASELINES if m not in exceed]
    if nrel:
        why.append(f"the QP met the limits by relaxing the task on {nrel} steps")
    if act["qp"] is not None and act["qp"] > lim * (1 + ACTUAL_MARGIN):
        why.append(
            f"the plant's joint rates under the QP reach {act['qp']:.3f} rad/s although the commands "
            f"stay within {lim}: the servos do not hold a command the closed chain cannot follow"
        )
    if inf_q:
        why.append(
            f"no joint rates within {lim} rad/s meet the task on {inf_q:.0%} of the sampled states "
            "(linear program, experiments.min_max_rate)"
        )
    return _settle(v, agree, why, ev.failing(sc))


def _rates_text(ev: Evidence, sc: str, mx: dict, act: dict) -> str:
    qp = ev.run(sc, "qp")
    relf, nrel = ev.extra(sc, "qp", "relaxed_fraction"), get(qp, "solver", "relaxed_steps")
    nfb = get(qp, "solver", "status_counts", "fallback", default=0)
    inf_q = ev.extra(sc, "qp", "infeasible_fraction")
    r0, rmax = ev.extra(sc, "qp", "min_max_rate_initial"), ev.extra(sc, "qp", "min_max_rate_max")
    return (
        "max |commanded| "
        + ", ".join(f"{m} {fmt(mx[m], '.3f')}" for m in METHODS)
        + " rad/s; max |actual| "
        + ", ".join(f"{m} {fmt(act[m], '.3f')}" for m in METHODS)
        + f"; QP relaxed (equality missed) on {fmt(nrel, 'd') if nrel is not None else 'n/a'} steps"
        + (f" ({relf:.1%})" if relf is not None else "")
        + (f", solver fallback on {nfb}" if nfb else "")
        + (
            f"; along the QP's path the task needs >= {fmt(r0, '.3f')} rad/s at t = 0 and up to "
            f"{fmt(rmax, '.3f')} rad/s (infeasible at 0.5 rad/s on {inf_q:.0%} of sampled states)"
            if inf_q is not None
            else ""
        )
    )


def higher_manipulability(ev: Evidence, scenario: str, figure: str) -> Verdict:
    """yes if the QP's time-mean of m^s/m^s(0) exceeds both pi's and gp's; partly if it exceeds one"""
    sc = scenario
    v = Verdict(
        f"manip_{sc}", f"{sc}: the QP keeps a higher m^s than pi and gp", figure, rule_of(higher_manipulability)
    )
    nm = {m: norm_mean(ev.run(sc, m), "ms") for m in METHODS}
    nf = {m: norm_final(ev.run(sc, m), "ms") for m in METHODS}
    t_win = None
    if any(ended_early(ev.run(sc, m)) for m in METHODS):
        t_win, wm = window_means(ev.traces, [ev.key(sc, m) for m in METHODS], "ms")
        if t_win is not None:
            nm = {m: wm[ev.key(sc, m)] for m in METHODS}
    v.numbers = {"time_mean": nm, "final": nf, "window_s": t_win}
    v.ours = (
        "time-mean m^s/m^s(0)"
        + (f" over the first {t_win:.2f} s (a run stopped there)" if t_win is not None else "")
        + ": "
        + ", ".join(f"{m} {fmt(nm[m], '.4f')}" for m in METHODS)
        + "; at each run's end: "
        + ", ".join(f"{m} {fmt(nf[m], '.4f')}" for m in METHODS)
    )
    if any(nm[m] is None for m in METHODS):
        v.why = "; ".join(why_not(ev.key(sc, m), ev.run(sc, m)) for m in METHODS if nm[m] is None)
        return v
    beats = [m for m in BASELINES if nm["qp"] > nm[m]]
    agree = "yes" if len(beats) == 2 else ("partly" if beats else "no")
    why = [f"QP - {m} = {nm['qp'] - nm[m]:+.4f}" for m in BASELINES] if agree != "yes" else []
    eq = get(ev.run(sc, "qp"), "tracking", "position_m", "max")
    if eq is not None and eq > TRACK_TOL:
        why.append(
            f"the QP's m^s is measured on a path that misses the reference by up to {eq * 1e3:.3g} mm "
            "(pi and gp follow it), so the three are not compared on the same task"
        )
    return _settle(v, agree, why, ev.failing(sc))


def _settle(v: Verdict, agree: str, why: list[str], failing: list[str]) -> Verdict:
    """Set the verdict, marked " (runs FAIL)" with the reasons when a run behind it FAILs."""
    if failing:
        agree += " (runs FAIL)"
        why = why + failing
    v.agree, v.why = agree, "; ".join(why)
    return v


def tracking(ev: Evidence) -> Verdict:
    """yes if all three methods complete and PASS with max target position error <= 1 cm; partly
    if some do"""
    v = Verdict(
        "track",
        "all three methods track the circle and the sine",
        "Figs. 6a, 8a (fig6_circle.png, fig8_sine.png)",
        rule_of(tracking),
    )
    parts, good, bad = [], 0, []
    for sc in ("circle", "sine"):
        for m in METHODS:
            s = ev.run(sc, m)
            e = get(s, "tracking", "position_m", "max")
            v.numbers[f"{sc}/{m}"] = e
            parts.append(f"{sc}/{m} {fmt(None if e is None else e * 1e3, '.3g')} mm")
            if is_ok(s) and e is not None and e <= TRACK_TOL:
                good += 1
            else:
                bad.append(why_not(ev.key(sc, m), s) or f"{sc}/{m}: max error {fmt(e, '.3g')} m > {TRACK_TOL} m")
    v.ours = "max target position error: " + ", ".join(parts)
    v.agree = "yes" if good == 6 else ("partly" if good else "no")
    v.why = "; ".join(bad)
    return v


@dataclass(frozen=True)
class Claim:
    """A claim function and the arguments that pick its figure (scenario, figure name)."""

    fn: Callable[..., Verdict]
    args: tuple = ()

    def __call__(self, ev: Evidence) -> Verdict:
        return self.fn(ev, *self.args)


CLAIMS: tuple[Claim, ...] = (
    Claim(stretch_to_singularity),
    Claim(self_motion_gain),
    Claim(alpha_influence),
    Claim(joint_rates, ("circle", "Fig. 7 (fig7_circle_rates.png)")),
    Claim(joint_rates, ("sine", "Fig. 9 (fig9_sine_rates.png)")),
    Claim(higher_manipulability, ("circle", "Fig. 6b (fig6_circle.png)")),
    Claim(higher_manipulability, ("sine", "Fig. 8b (fig8_sine.png)")),
    Claim(tracking),
)

# The rules, by claim kind (printed beside the table in the report).
RULES = {
    "fig3": rule_of(stretch_to_singularity),
    "self_motion": rule_of(self_motion_gain),
    "alpha": rule_of(alpha_influence),
    "rates": rule_of(joint_rates),
    "manip": rule_of(higher_manipulability),
    "track": rule_of(tracking),
}


def rules_preamble() -> list[str]:
    """The claims section's heading and the rules every verdict follows (both report layouts open with it)."""
    return [
        "## The paper's claims\n",
        "Every number below is computed from the runs' `summary.json` (and `report_extra.json`); "
        "'normalized' divides by the value at t = 0. The rules:\n",
        *[f"- **{k}**: {v}" for k, v in RULES.items()],
        "",
    ]


def claims_table(
    summaries: Mapping[str, Mapping],
    extras: Mapping[str, Mapping] | None = None,
    sweep: Mapping | None = None,
    reading: str = "baseline",
    traces: Mapping | None = None,
) -> list[dict]:
    """The paper's claims against our runs of `reading`: one row {id, claim, figure, rule, ours,
    agree, why} per claim of CLAIMS (see :class:`Evidence` for the arguments)."""
    ev = Evidence(summaries, extras, sweep, reading, traces)
    return [claim(ev).row() for claim in CLAIMS]
