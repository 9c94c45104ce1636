"""`mjspace paper`: reproduce the paper's experiments (Figs. 3-9) and an ablation of its open readings.

    mjspace paper [--out DIR] [--quick] [--jobs N]

writes DIR (default runs/paper-<UTC time>/) with

    report.md         figures, the claims table, the ablation table, every run's verdict, wall time
    report.json       the same tables as data
    figures/*.png     Figs. 3-9, the ablation and the predicted-base-twist figure
    runs/<key>/       one run folder per closed-loop run (summary.json, timeseries.npz, ...)

The tables are functions of the run summaries (:func:`claims_table`, :func:`ablation_table`,
:func:`runs_table`): every number in them is computed from summary.json (plus the few
trace-derived quantities in report_extra.json, see experiments.py), never typed in, and
each "agree?" follows the rule printed beside it. Runs that fault, tear their welds or
raise are reported as such; the report is written whatever happens.

Exit status: 0 the report was written; 1 written, but a run raised an exception (a bug,
not a result: see its traceback in runs/<key>/report_extra.json); 2 bad usage; 130 interrupted
(the report of what finished is still written).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
import time
from collections.abc import Mapping
from datetime import UTC, datetime
from pathlib import Path

import numpy as np

from .experiments import READINGS, RunSpec, load_trace, plan, run_all

__all__ = [
    "main",
    "reproduce",
    "rerender",
    "load_records",
    "claims_table",
    "ablation_table",
    "runs_table",
    "markdown_table",
    "write_report",
    "readme_section",
    "PAPER_SELF_MOTION_GAIN",
    "RULES",
]

PAPER_SELF_MOTION_GAIN = 0.7676  # Sec. 4.1: "m^w ... is increased by 76.76%"
RATE_LIMIT = 0.5  # [rad/s] Sec. 4.2
METHODS = ("pi", "gp", "qp")
METHOD_NAMES = {"pi": "pseudoinverse", "gp": "gradient projection", "qp": "QP (paper)"}

# The rules by which "agree?" is decided (printed in the report beside the table).
GAIN_FACTOR = 1.5  # self-motion gain agrees within a factor 1.5 of 76.76 %
ALPHA_SPREAD = 0.10  # "little influence": spread of the time-mean normalized m^s over alpha > 0 <= 10 % of alpha = 35's
TRACK_TOL = 0.01  # [m] "tracks": max target position error <= 1 cm over the run
SINGULAR_TOL = 0.05  # Fig. 3 "falls to zero": index at the last reachable stretch <= 5 % of its maximum
RULES = {
    "fig3": f"yes if both m^w and m^s at the last reachable stretch are <= {SINGULAR_TOL:.0%} of their maximum "
    "and the maximum lies inside the sweep",
    "self_motion": f"yes if our gain is within a factor {GAIN_FACTOR} of +76.76 %; partly if positive but outside; "
    "no if <= 0",
    "alpha": f"yes if the time-mean of m^s/m^s(0) varies by <= {ALPHA_SPREAD:.0%} (of alpha = 35's) over the "
    "alphas > 0; no otherwise",
    "rates": "yes if the QP commands no rate beyond 0.5 rad/s while pi and gp both command beyond it; partly if "
    "the QP stays within but only one of pi, gp exceeds (the plant's actual rates are reported beside)",
    "manip": "yes if the QP's time-mean of m^s/m^s(0) exceeds both pi's and gp's; partly if it exceeds one",
    "track": f"yes if all three methods complete validly with max target position error <= {TRACK_TOL * 100:g} cm; "
    "partly if some do",
}


# ======================================================================================
# reading the summaries
# ======================================================================================


def _get(d, *path, default=None):
    for p in path:
        if not isinstance(d, Mapping) or p not in d:
            return default
        d = d[p]
    return d


def _norm_mean(s: Mapping | None, index: str) -> float | None:
    """Time-mean of m(t)/m(0) for index 'mw' or 'ms' from a summary."""
    mean, init = _get(s, "manipulability", index, "mean"), _get(s, "manipulability", index, "initial")
    if mean is None or not init:
        return None
    return mean / init


def _norm_final(s: Mapping | None, index: str) -> float | None:
    return _get(s, "manipulability", index, "final_over_initial")


def _ok(s: Mapping | None) -> bool:
    return bool(s) and s.get("ended") == "completed" and bool(s.get("valid"))


def _why(key: str, s: Mapping | None) -> str:
    if not s:
        return f"{key}: not run"
    if s.get("ended") == "completed" and s.get("valid"):
        return ""
    stop = s.get("stopped_at") or {}
    where = f" at t = {stop['time']:.3f} s" if stop.get("time") is not None else ""
    return f"{key}: ended {s.get('ended')!r}{where}, invalid ({s.get('invalid_reason')})"


def _pct(x, digits=1):
    return "n/a" if x is None else f"{100 * x:+.{digits}f} %"


def _f(x, fmt=".3g"):
    return "n/a" if x is None or (isinstance(x, float) and not math.isfinite(x)) else format(x, fmt)


def _k(reading: str, scenario: str, method: str, suffix: str = "") -> str:
    return f"{reading}-{scenario}-{method}{suffix}"


def _alpha_runs(summaries: Mapping[str, Mapping], reading: str = "baseline") -> list[tuple[float, str]]:
    """(alpha, key) of the circle/qp runs of a reading, sorted by alpha."""
    out = []
    for key, s in summaries.items():
        if key == _k(reading, "circle", "qp") or key.startswith(_k(reading, "circle", "qp") + "-alpha="):
            a = _get(s, "parameters", "controller", "alpha")
            if a is None and "-alpha=" in key:
                a = float(key.split("-alpha=")[1])
            if a is not None:
                out.append((float(a), key))
    return sorted(out)


def _window_means(traces: Mapping | None, keys: list[str], index: str) -> tuple[float | None, dict]:
    """Time-mean of m/m(0) of each run over the window all of them cover, [0, t_common], from traces.

    Used when a run stopped early: its summary's mean covers a shorter time than the others'.
    Returns (t_common, {key: mean}); (None, {}) when a trace is missing.
    """
    if not traces or any(traces.get(k) is None for k in keys):
        return None, {}
    t_end = min(float(traces[k]["time"][-1]) for k in keys)
    out = {}
    for k in keys:
        t, m = np.asarray(traces[k]["time"]), np.asarray(traces[k][index], float)
        sel = t <= t_end + 1e-9
        out[k] = float(np.mean(m[sel] / m[0]))
    return t_end, out


def _ended_early(s: Mapping | None) -> bool:
    return not s or s.get("ended") != "completed"


def _extra(extras: Mapping | None, key: str, name: str):
    return _get(extras or {}, key, name)


# ======================================================================================
# the tables (pure functions of the summaries)
# ======================================================================================


def claims_table(
    summaries: Mapping[str, Mapping],
    extras: Mapping[str, Mapping] | None = None,
    sweep: Mapping | None = None,
    reading: str = "baseline",
    traces: Mapping | None = None,
) -> list[dict]:
    """The paper's claims against our runs of `reading`: a list of rows
    {id, claim, figure, ours, agree, why, rule}.

    `summaries` maps run keys (experiments.plan: "<reading>-<scenario>-<method>[-alpha=A]")
    to summary.json dicts; `extras` the report_extra.json "extra" dicts (optional: the
    relaxed and infeasible fractions and the index's end trend come from there); `sweep` the
    Fig. 3 sweep; `traces` (optional) the runs' time series: when a run of a comparison
    stopped early, the time-means are then compared over the window all runs cover, not
    over each run's own length. Nothing is run here.
    """
    S = lambda sc, m, suf="": summaries.get(_k(reading, sc, m, suf))  # noqa: E731
    rows = []

    # --- Fig. 3 ----------------------------------------------------------------------
    row = {
        "id": "fig3",
        "claim": "m^w and m^s fall to zero as the arms stretch to the singular configuration",
        "figure": "Fig. 3 (fig3_stretch.png)",
        "rule": RULES["fig3"],
    }
    data = _get(sweep, "data") if _get(sweep, "ok") else None
    if data is None:
        row.update(
            ours="sweep failed",
            agree="undecided",
            why=(str(_get(sweep, "error", default="not run")).strip().splitlines() or ["not run"])[-1],
        )
    else:
        c = data["continuation"]
        mw, ms, x = np.asarray(c["mw"]), np.asarray(c["ms"]), np.asarray(c["x"])
        lw, ls = mw[-1] / mw.max(), ms[-1] / ms.max()
        mn = data["min_norm"]
        mnw = np.asarray(mn["mw"])
        interior = mw.argmax() < len(mw) - 1 and ms.argmax() < len(ms) - 1
        row["ours"] = (
            f"continuation from x = {x[0]:.2f} m to its reach limit x = {x[-1]:.4f} m: m^w/max = {lw:.2g}, "
            f"m^s/max = {ls:.2g} there (maxima at x = {x[mw.argmax()]:.2f}, {x[ms.argmax()]:.2f} m); "
            f"min-norm grasps reach x = {data['reach_limit']['last_reachable']:.4f} m "
            f"(m^w/max = {mnw[-1] / mnw.max():.2g})"
        )
        ok = lw <= SINGULAR_TOL and ls <= SINGULAR_TOL and interior
        row["agree"] = "yes" if ok else "no"
        row["why"] = "" if ok else "the index does not fall to zero at the last reachable point"
    rows.append(row)

    # --- Fig. 4: self-motion gain ----------------------------------------------------
    key = _k(reading, "self_motion", "qp")
    s = S("self_motion", "qp")
    row = {
        "id": "self_motion",
        "claim": "self-motion raises m^w by 76.76 % over the min-norm initial configuration",
        "figure": "Fig. 4 (fig4_self_motion.png)",
        "rule": RULES["self_motion"],
    }
    foi = _norm_final(s, "mw")
    if foi is None:
        row.update(ours="no result", agree="undecided", why=_why(key, s) or "no m^w in the summary")
    else:
        gain = foi - 1.0
        dur = _get(s, "parameters", "trajectory", "duration")
        trend = _extra(extras, key, "index_trend_end_per_s")
        alpha = _get(s, "parameters", "controller", "alpha")
        row["ours"] = (
            f"{_pct(gain, 2)} after {_f(dur, 'g')} s (alpha = {_f(alpha, 'g')}"
            f", grad log m^w: {_get(s, 'parameters', 'controller', 'normalize_gradient')}); "
            f"m^w/m^w(0) still changing at {_f(trend, '.3g')} /s at the end"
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
        if not _ok(s):
            why.append(_why(key, s))
        row.update(agree=agree if _ok(s) else f"{agree} (run invalid)", why="; ".join(why))
    rows.append(row)

    # --- Fig. 5: alpha -----------------------------------------------------------------
    row = {
        "id": "alpha",
        "claim": "within an appropriate range alpha has little influence on m^s (circle)",
        "figure": "Fig. 5 (fig5_alpha.png)",
        "rule": RULES["alpha"],
    }
    runs = _alpha_runs(summaries, reading)
    vals = [(a, _norm_mean(summaries[k], "ms"), k) for a, k in runs]
    t_win = None
    if any(_ended_early(summaries[k]) for _, k in runs):
        t_win, wm = _window_means(traces, [k for _, k in runs], "ms")
        if t_win is not None:
            vals = [(a, wm[k], k) for a, _, k in vals]
    bad = [_why(k, summaries[k]) for _, _, k in vals if not _ok(summaries[k])]
    pos = [(a, v) for a, v, _ in vals if a > 0 and v is not None]
    ref = next((v for a, v, _ in vals if a == 35.0), None)
    row["ours"] = (
        ", ".join(f"alpha {a:g}: {_f(v, '.4f')}" for a, v, _ in vals)
        + " (time-mean of m^s/m^s(0)"
        + (f" over the first {t_win:.2f} s, which every run covers)" if t_win is not None else ")")
    )
    if len(pos) < 2 or not ref:
        row.update(
            agree="undecided", why="fewer than two alphas > 0 with results" + ("; " + "; ".join(bad) if bad else "")
        )
    else:
        spread = (max(v for _, v in pos) - min(v for _, v in pos)) / ref
        a0 = next((v for a, v, _ in vals if a == 0.0), None)
        row["ours"] += f"; spread over alpha > 0 = {spread:.1%} of alpha 35's"
        if a0 is not None:
            row["ours"] += f"; alpha 35 vs alpha 0: {_pct(ref / a0 - 1, 2)}"
        agree = "yes" if spread <= ALPHA_SPREAD else "no"
        why = [] if agree == "yes" else [f"spread {spread:.1%} > {ALPHA_SPREAD:.0%}"]
        if a0 is not None and abs(ref / a0 - 1) < 0.01:
            why.append(
                "alpha = 0 gives nearly the same m^s: the gradient term barely acts, so 'little influence' "
                "holds trivially"
            )
        if bad:
            agree += " (some runs invalid)"
            why += bad
        row.update(agree=agree, why="; ".join(why))
    rows.append(row)

    # --- Figs. 7, 9: joint rates -----------------------------------------------------------
    for sc, fig in (("circle", "Fig. 7 (fig7_circle_rates.png)"), ("sine", "Fig. 9 (fig9_sine_rates.png)")):
        row = {
            "id": f"rates_{sc}",
            "claim": f"{sc}: the QP keeps |thetadot| <= 0.5 rad/s; pi and gp exceed it",
            "figure": fig,
            "rule": RULES["rates"],
        }
        mx = {m: _get(S(sc, m), "joint_rates", "max_commanded") for m in METHODS}
        act = {m: _get(S(sc, m), "joint_rates", "max_actual") for m in METHODS}
        qkey = _k(reading, sc, "qp")
        relf = _extra(extras, qkey, "relaxed_fraction")
        nrel = _get(S(sc, "qp"), "solver", "relaxed_steps")
        nfb = _get(S(sc, "qp"), "solver", "status_counts", "fallback", default=0)
        inf_q = _extra(extras, qkey, "infeasible_fraction")
        r0, rmax = _extra(extras, qkey, "min_max_rate_initial"), _extra(extras, qkey, "min_max_rate_max")
        row["ours"] = (
            "max |commanded| "
            + ", ".join(f"{m} {_f(mx[m], '.3f')}" for m in METHODS)
            + " rad/s; max |actual| "
            + ", ".join(f"{m} {_f(act[m], '.3f')}" for m in METHODS)
            + f"; QP relaxed (equality missed) on {_f(nrel, 'd') if nrel is not None else 'n/a'} steps"
            + (f" ({relf:.1%})" if relf is not None else "")
            + (f", solver fallback on {nfb}" if nfb else "")
            + (
                f"; along the QP's path the task needs >= {_f(r0, '.3f')} rad/s at t = 0 and up to "
                f"{_f(rmax, '.3f')} rad/s (infeasible at 0.5 rad/s on {inf_q:.0%} of sampled states)"
                if inf_q is not None
                else ""
            )
        )
        if any(mx[m] is None for m in METHODS):
            row.update(
                agree="undecided", why="; ".join(_why(_k(reading, sc, m), S(sc, m)) for m in METHODS if mx[m] is None)
            )
        else:
            lim = _get(S(sc, "qp"), "joint_rates", "limit", default=RATE_LIMIT)
            qp_in = _get(S(sc, "qp"), "joint_rates", "commanded_limit_violations") == 0
            exceed = [m for m in ("pi", "gp") if mx[m] > lim * (1 + 1e-9)]
            agree = "yes" if qp_in and len(exceed) == 2 else ("partly" if qp_in and exceed else "no")
            why = []
            if not qp_in:
                why.append(f"the QP commands rates beyond {lim} rad/s")
            for m in ("pi", "gp"):
                if m not in exceed:
                    why.append(f"{m} stays within {lim} rad/s (max {mx[m]:.3f}) on this trajectory")
            if nrel:
                why.append(f"the QP met the limits by relaxing the task on {nrel} steps")
            if act["qp"] is not None and act["qp"] > lim * 1.01:
                why.append(
                    f"the plant's joint rates under the QP reach {act['qp']:.3f} rad/s although the commands "
                    f"stay within {lim}: the servos do not hold a command the closed chain cannot follow"
                )
            if inf_q:
                why.append(
                    f"no joint rates within {lim} rad/s meet the task on {inf_q:.0%} of the sampled states "
                    "(linear program, experiments.min_max_rate)"
                )
            inval = [_why(_k(reading, sc, m), S(sc, m)) for m in METHODS if not _ok(S(sc, m))]
            if inval:
                agree += " (runs invalid)"
                why += inval
            row.update(agree=agree, why="; ".join(why))
        rows.append(row)

    # --- Figs. 6b, 8b: manipulability ------------------------------------------------------
    for sc, fig in (("circle", "Fig. 6b (fig6_circle.png)"), ("sine", "Fig. 8b (fig8_sine.png)")):
        row = {
            "id": f"manip_{sc}",
            "claim": f"{sc}: the QP keeps a higher m^s than pi and gp",
            "figure": fig,
            "rule": RULES["manip"],
        }
        nm = {m: _norm_mean(S(sc, m), "ms") for m in METHODS}
        nf = {m: _norm_final(S(sc, m), "ms") for m in METHODS}
        t_win = None
        if any(_ended_early(S(sc, m)) for m in METHODS):
            keys = [_k(reading, sc, m) for m in METHODS]
            t_win, wm = _window_means(traces, keys, "ms")
            if t_win is not None:
                nm = {m: wm[_k(reading, sc, m)] for m in METHODS}
        row["ours"] = (
            "time-mean m^s/m^s(0)"
            + (f" over the first {t_win:.2f} s (a run stopped there)" if t_win is not None else "")
            + ": "
            + ", ".join(f"{m} {_f(nm[m], '.4f')}" for m in METHODS)
            + "; at each run's end: "
            + ", ".join(f"{m} {_f(nf[m], '.4f')}" for m in METHODS)
        )
        if any(nm[m] is None for m in METHODS):
            row.update(
                agree="undecided", why="; ".join(_why(_k(reading, sc, m), S(sc, m)) for m in METHODS if nm[m] is None)
            )
        else:
            beats = [m for m in ("pi", "gp") if nm["qp"] > nm[m]]
            agree = "yes" if len(beats) == 2 else ("partly" if beats else "no")
            why = [f"QP - {m} = {nm['qp'] - nm[m]:+.4f}" for m in ("pi", "gp")] if agree != "yes" else []
            eq = _get(S(sc, "qp"), "tracking", "position_m", "max")
            if eq is not None and eq > TRACK_TOL:
                why.append(
                    f"the QP's m^s is measured on a path that misses the reference by up to {eq * 1e3:.3g} mm "
                    "(pi and gp follow it), so the three are not compared on the same task"
                )
            inval = [_why(_k(reading, sc, m), S(sc, m)) for m in METHODS if not _ok(S(sc, m))]
            if inval:
                agree += " (runs invalid)"
                why += inval
            row.update(agree=agree, why="; ".join(why))
        rows.append(row)

    # --- tracking --------------------------------------------------------------------------
    row = {
        "id": "track",
        "claim": "all three methods track the circle and the sine",
        "figure": "Figs. 6a, 8a (fig6_circle.png, fig8_sine.png)",
        "rule": RULES["track"],
    }
    parts, good, bad = [], 0, []
    for sc in ("circle", "sine"):
        for m in METHODS:
            s = S(sc, m)
            e = _get(s, "tracking", "position_m", "max")
            parts.append(f"{sc}/{m} {_f(None if e is None else e * 1e3, '.3g')} mm")
            if _ok(s) and e is not None and e <= TRACK_TOL:
                good += 1
            else:
                bad.append(_why(_k(reading, sc, m), s) or f"{sc}/{m}: max error {_f(e, '.3g')} m > {TRACK_TOL} m")
    row["ours"] = "max target position error: " + ", ".join(parts)
    row["agree"] = "yes" if good == 6 else ("partly" if good else "no")
    row["why"] = "; ".join(bad)
    rows.append(row)
    return rows


def ablation_table(
    summaries: Mapping[str, Mapping],
    extras: Mapping[str, Mapping] | None = None,
    readings=READINGS,
    traces: Mapping | None = None,
) -> list[dict]:
    """Each reading against each claim it can move: rows {claim, <reading name>: cell, ...}.
    `traces` as in :func:`claims_table` (common-window comparison when a run stopped early)."""
    names = [r.name for r in readings]

    def cell(reading, fn):
        try:
            return fn(reading)
        except (TypeError, KeyError, ZeroDivisionError):
            return "n/a"

    def S(r, sc, m):
        return summaries.get(_k(r, sc, m))

    def status(r, sc, m):
        return _tag(S(r, sc, m))

    def gain(r):
        v = _norm_final(S(r, "self_motion", "qp"), "mw")
        return ("n/a" if v is None else _pct(v - 1, 2)) + status(r, "self_motion", "qp")

    def qp_vs_pi(sc):
        def f(r):
            q, p = _norm_mean(S(r, sc, "qp"), "ms"), _norm_mean(S(r, sc, "pi"), "ms")
            win = ""
            if _ended_early(S(r, sc, "qp")) or _ended_early(S(r, sc, "pi")):
                t_win, wm = _window_means(traces, [_k(r, sc, "qp"), _k(r, sc, "pi")], "ms")
                if t_win is not None:
                    q, p, win = wm[_k(r, sc, "qp")], wm[_k(r, sc, "pi")], f" over the first {t_win:.2f} s"
            if q is None or p is None:
                return "n/a" + status(r, sc, "qp") + status(r, sc, "pi")
            return (
                f"{q - p:+.4f}{win} ({'QP higher' if q > p else 'QP not higher'})"
                + status(r, sc, "qp")
                + status(r, sc, "pi")
            )

        return f

    def feas(sc):
        def f(r):
            s = S(r, sc, "qp")
            n, steps = _get(s, "solver", "relaxed_steps"), _get(s, "steps")
            mx = _get(s, "joint_rates", "max_commanded")
            if n is None:
                return "n/a" + status(r, sc, "qp")
            frac = _extra(extras, _k(r, sc, "qp"), "relaxed_fraction")
            frac = frac if frac is not None else (n / steps if steps else None)
            pct = _f(None if frac is None else 100 * frac, ".1f")
            return f"{n} relaxed ({pct} %), max {_f(mx, '.3f')} rad/s" + status(r, sc, "qp")

        return f

    def infeas(sc):
        def f(r):
            k = _k(r, sc, "qp")
            fr, r0 = _extra(extras, k, "infeasible_fraction"), _extra(extras, k, "min_max_rate_initial")
            if fr is None:
                return "n/a" + status(r, sc, "qp")
            return f"{fr:.0%} of states; needs {_f(r0, '.3f')} rad/s at t = 0" + status(r, sc, "qp")

        return f

    def pi_over(sc):
        def f(r):
            mx = _get(S(r, sc, "pi"), "joint_rates", "max_commanded")
            return f"{_f(mx, '.3f')} rad/s" + status(r, sc, "pi")

        return f

    def track(sc):
        def f(r):
            e = [_get(S(r, sc, m), "tracking", "position_m", "max") for m in ("pi", "qp")]
            return (
                "pi "
                + _f(None if e[0] is None else 1e3 * e[0], ".3g")
                + " mm, qp "
                + _f(None if e[1] is None else 1e3 * e[1], ".3g")
                + " mm"
            )

        return f

    def keys_of(r):
        return [k for k in summaries if k.startswith(r + "-")]

    def valid(r):
        ks = keys_of(r)
        ok = sum(_ok(summaries[k]) for k in ks)
        val = sum(bool(_get(summaries[k], "validation", "passed")) for k in ks)
        return f"{ok}/{len(ks)} valid, {val}/{len(ks)} pass momentum validation"

    def bt_err(which):
        def f(r):
            v = [_extra(extras, k, which) for k in keys_of(r)]
            v = [x for x in v if x is not None]
            return "n/a" if not v else f"max {max(v):.3g} (budget 0.01)"

        return f

    claims = [
        ("self-motion gain of m^w (paper +76.76 %)", gain),
        ("circle: QP - pi, time-mean m^s/m^s(0)", qp_vs_pi("circle")),
        ("sine: QP - pi, time-mean m^s/m^s(0)", qp_vs_pi("sine")),
        ("circle: QP feasibility at 0.5 rad/s", feas("circle")),
        ("sine: QP feasibility at 0.5 rad/s", feas("sine")),
        ("circle: task infeasible at 0.5 rad/s along the QP's path", infeas("circle")),
        ("sine: task infeasible at 0.5 rad/s along the QP's path", infeas("sine")),
        ("circle: pi max commanded rate", pi_over("circle")),
        ("sine: pi max commanded rate", pi_over("sine")),
        ("circle: max position error", track("circle")),
        ("sine: max position error", track("sine")),
        ("runs valid / momentum validation passed", valid),
        ("base twist: judge (target in) vs plant, relative", bt_err("base_twist_err_judge")),
        ("base twist: controller's own model vs plant, relative", bt_err("base_twist_err_controller_model")),
    ]
    return [{"claim": c, **{n: cell(n, fn) for n in names}} for c, fn in claims]


def runs_table(
    summaries: Mapping[str, Mapping],
    extras: Mapping[str, Mapping] | None = None,
    walls: Mapping[str, float] | None = None,
) -> list[dict]:
    """One row per run: how it ended, validity, the momentum-validation verdict and which checks failed."""
    rows = []
    for key, s in summaries.items():
        checks = _get(s, "validation", "checks", default=[]) or []
        failed = [
            f"{c['name']} ({_f(c.get('value'), '.2g')} > {_f(c.get('budget'), '.0e')})"
            for c in checks
            if not c.get("passed")
        ]
        stop = s.get("stopped_at") or {}
        rows.append(
            {
                "run": key,
                "ended": str(s.get("ended"))
                + (f" at t = {stop['time']:.3f} s" if stop.get("time") is not None else ""),
                "valid": "yes" if s.get("valid") else f"no: {s.get('invalid_reason')}",
                "validation": (
                    "pass" if _get(s, "validation", "passed") else ("FAIL: " + "; ".join(failed) if failed else "n/a")
                ),
                "base twist err (judge / controller model)": (
                    f"{_f(_extra(extras, key, 'base_twist_err_judge'), '.2g')} / "
                    f"{_f(_extra(extras, key, 'base_twist_err_controller_model'), '.2g')}"
                ),
                "max err [mm]": _f(
                    None
                    if _get(s, "tracking", "position_m", "max") is None
                    else 1e3 * _get(s, "tracking", "position_m", "max"),
                    ".3g",
                ),
                "max rate [rad/s]": _f(_get(s, "joint_rates", "max_commanded"), ".3f"),
                "relaxed / fallback steps": (
                    f"{_get(s, 'solver', 'relaxed_steps')} / "
                    f"{_get(s, 'solver', 'status_counts', 'fallback', default=0)}"
                    if _get(s, "solver", "relaxed_steps") is not None
                    else "n/a"
                ),
                "infeasible at limit": _f(
                    None
                    if _extra(extras, key, "infeasible_fraction") is None
                    else 100 * _extra(extras, key, "infeasible_fraction"),
                    ".0f",
                )
                + " %",
                "wall [s]": _f((walls or {}).get(key), ".1f"),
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


# ======================================================================================
# figures
# ======================================================================================


def _plt():
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    return plt


def _tag(s) -> str:
    """Short legend suffix for a run that did not complete validly."""
    if _ok(s):
        return ""
    stop = (s or {}).get("stopped_at") or {}
    return f" [{(s or {}).get('ended', 'not run')}" + (
        f" at {stop['time']:.2f} s]" if stop.get("time") is not None else "]"
    )


def _legend(ax, **kw):
    if ax.get_legend_handles_labels()[0]:
        ax.legend(**kw)


def _note_missing(ax, key, s):
    ax.text(
        0.5,
        0.5,
        (_why(key, s) or f"{key}: no trace").replace(", invalid", "\ninvalid"),
        ha="center",
        va="center",
        transform=ax.transAxes,
        fontsize=7,
        color="crimson",
        wrap=True,
    )


def _stop_marker(ax, s, tr):
    if s and s.get("ended") != "completed" and tr is not None and len(tr.get("time", [])):
        ax.axvline(tr["time"][-1], color="crimson", ls=":", lw=1)


def fig3(sweep: Mapping | None, path: Path) -> Path:
    plt = _plt()
    fig, (a, b) = plt.subplots(1, 2, figsize=(11, 4.4))
    data = _get(sweep, "data") if _get(sweep, "ok") else None
    if data is None:
        for ax in (a, b):
            ax.text(
                0.5,
                0.5,
                "Fig. 3 sweep failed:\n" + str(_get(sweep, "error", default="not run"))[-300:],
                ha="center",
                va="center",
                transform=ax.transAxes,
                fontsize=7,
                color="crimson",
            )
    else:
        shapes = data.get("shapes") or []
        cols = plt.cm.viridis(np.linspace(0, 0.85, max(len(shapes), 1)))
        # one common scale: the largest semi-axis over all shown stretches is drawn 0.4 m long
        longest = max(
            [1.0 / np.sqrt(max(np.linalg.eigvalsh(np.asarray(sh["Mxy"])).min(), 1e-300)) for sh in shapes] or [1.0]
        )
        scale = 0.4 / longest
        for sh, c in zip(shapes, cols):
            for arm in ("arm0", "arm1"):
                p = np.asarray(sh[arm])
                a.plot(p[:, 0], p[:, 1], "-o", color=c, ms=2, lw=1.2)
            t = np.asarray(sh["target"])
            M = np.asarray(sh["Mxy"])
            w, V = np.linalg.eigh(M)
            ax_len = 1.0 / np.sqrt(np.maximum(w, 1e-300))
            ang = np.linspace(0, 2 * np.pi, 100)
            e = (V @ (np.diag(ax_len * scale) @ np.vstack([np.cos(ang), np.sin(ang)]))).T + t[:2]
            a.plot(e[:, 0], e[:, 1], color=c, lw=1.5, label=f"x = {sh['x']:.2f} m")
        a.set_aspect("equal")
        a.set_xlabel("x [m]")
        a.set_ylabel("y [m]")
        a.set_title("(a) arms (top view) and target-velocity ellipses\n(x-y section, common scale)", fontsize=9)
        _legend(a, fontsize=7)
        c, mn = data["continuation"], data["min_norm"]
        for d, ls, lab in ((c, "-", "continuation"), (mn, "o--", "min-norm per x")):
            x = np.asarray(d["x"])
            for key, col in (("mw", "C0"), ("ms", "C1")):
                v = np.asarray(d[key])
                name = "m^w" if key == "mw" else "m^s (u=+x)"
                b.plot(x, v / v.max(), ls, color=col, ms=3, lw=1.3, label=f"{name}, {lab}")
        rl = data["reach_limit"]
        b.axvline(rl["last_reachable"], color="k", ls=":", lw=1, label=f"reach limit {rl['last_reachable']:.3f} m")
        b.set_xlabel("target x [m]")
        b.set_ylabel("normalized by the maximum")
        b.set_title("(b) normalized manipulability as the arms stretch", fontsize=9)
        _legend(b, fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def fig4(s, tr, key, path: Path) -> Path:
    plt = _plt()
    fig, axs = plt.subplots(1, 3, figsize=(13, 3.8))
    if tr is None:
        for ax in axs:
            _note_missing(ax, key, s)
    else:
        t = tr["time"]
        axs[0].plot(t, tr["mw"] / tr["mw"][0], label="ours (QP)")
        axs[0].axhline(1 + PAPER_SELF_MOTION_GAIN, color="gray", ls="--", label="paper's final (+76.76 %)")
        axs[0].set_ylabel("m^w / m^w(0)")
        _legend(axs[0], fontsize=7)
        axs[0].set_title("(b) normalized m^w", fontsize=9)
        bp = tr["base_pos"] - tr["base_pos"][0]
        for i, c in enumerate("xyz"):
            axs[1].plot(t, 1e3 * bp[:, i], label=f"base {c}")
        axs[1].set_ylabel("base displacement [mm]")
        _legend(axs[1], fontsize=7)
        axs[1].set_title("(a) base motion", fontsize=9)
        axs[2].plot(t, tr["theta"], lw=0.9)
        axs[2].set_ylabel("joint angles [rad]")
        axs[2].set_title("(a) joint motion (14 joints)", fontsize=9)
        for ax in axs:
            ax.set_xlabel("t [s]")
            _stop_marker(ax, s, tr)
    fig.suptitle("Fig. 4: self-motion, target held at [2.5, 0, 0] m", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def fig5(summaries, traces, path: Path) -> Path:
    plt = _plt()
    fig, ax = plt.subplots(figsize=(6.5, 4))
    runs = _alpha_runs(summaries)
    for a, key in runs:
        tr = traces.get(key)
        if tr is None:
            ax.plot([], [], label=f"alpha {a:g}: {summaries[key].get('ended')} (no trace)")
            continue
        ax.plot(tr["time"], tr["ms"] / tr["ms"][0], label=f"alpha = {a:g}" + _tag(summaries[key]))
        _stop_marker(ax, summaries[key], tr)
    ax.set_xlabel("t [s]")
    ax.set_ylabel("m^s / m^s(0)")
    ax.set_title("Fig. 5: circle, QP, different alpha", fontsize=10)
    _legend(ax, fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def fig_paths(summaries, traces, scenario: str, title: str, path: Path, reading: str = "baseline") -> Path:
    """Figs. 6, 8: (a) target path actual vs desired and the base's path, (b) normalized m^s per method."""
    plt = _plt()
    fig, axs = plt.subplots(1, 3, figsize=(14, 4.2))
    for i, m in enumerate(METHODS):
        key = _k(reading, scenario, m)
        tr, s = traces.get(key), summaries.get(key)
        if tr is None:
            _note_missing(axs[1], key, s)
            continue
        if i == 0:
            axs[0].plot(
                tr["target_pos_des"][:, 0], tr["target_pos_des"][:, 1], "k--", lw=2.5, alpha=0.4, label="desired"
            )
        axs[0].plot(tr["target_pos"][:, 0], tr["target_pos"][:, 1], lw=1, label=f"target, {m}")
        bp = tr["base_pos"]
        axs[1].plot(1e3 * bp[:, 0], 1e3 * bp[:, 1], lw=1, label=f"base, {m}")
        axs[2].plot(tr["time"], tr["ms"] / tr["ms"][0], label=METHOD_NAMES[m] + _tag(s))
        _stop_marker(axs[2], s, tr)
    axs[0].set_aspect("equal", adjustable="datalim")
    axs[0].set_xlabel("x [m]")
    axs[0].set_ylabel("y [m]")
    axs[0].set_title("(a) target path", fontsize=9)
    axs[1].set_xlabel("base x [mm]")
    axs[1].set_ylabel("base y [mm]")
    axs[1].set_title("(a) base path (magnified)", fontsize=9)
    axs[2].set_xlabel("t [s]")
    axs[2].set_ylabel("m^s / m^s(0)")
    axs[2].set_title("(b) normalized m^s", fontsize=9)
    for ax in axs:
        _legend(ax, fontsize=7)
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def fig_rates(summaries, traces, scenario: str, title: str, path: Path, reading: str = "baseline") -> Path:
    """Figs. 7, 9: commanded joint rates of pi, gp, qp against the 0.5 rad/s limit."""
    plt = _plt()
    fig, axs = plt.subplots(1, 3, figsize=(14, 3.8), sharey=True)
    for ax, m in zip(axs, METHODS):
        key = _k(reading, scenario, m)
        tr, s = traces.get(key), summaries.get(key)
        ax.set_title(f"({'abc'[METHODS.index(m)]}) {METHOD_NAMES[m]}", fontsize=9)
        if tr is None:
            _note_missing(ax, key, s)
            continue
        act = np.asarray(tr.get("active", np.ones(len(tr["time"]), bool)), bool)
        ax.plot(tr["time"][act], tr["command"][act], lw=0.8)
        ax.set_yscale("symlog", linthresh=1.0)  # linear within +-1 rad/s, logarithmic beyond
        lim = _get(s, "joint_rates", "limit", default=RATE_LIMIT)
        for sgn in (1, -1):
            ax.axhline(sgn * lim, color="k", ls="--", lw=1)
        ax.set_xlabel("t [s]")
        _stop_marker(ax, s, tr)
    axs[0].set_ylabel("commanded joint rate [rad/s] (symlog)")
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def fig_feasibility(summaries, traces, path: Path, reading: str = "baseline") -> Path:
    """Smallest max joint rate that meets the task, along each run's own path, against the limit."""
    plt = _plt()
    fig, axs = plt.subplots(1, 2, figsize=(12, 3.8), sharey=True)
    for ax, sc in zip(axs, ("circle", "sine")):
        for m in METHODS:
            key = _k(reading, sc, m)
            tr = traces.get(key)
            if tr is None or "feas_rate" not in tr or not len(tr["feas_rate"]):
                continue
            ax.plot(tr["feas_time"], tr["feas_rate"], label=f"along {m}'s path" + _tag(summaries.get(key)))
        ax.axhline(RATE_LIMIT, color="k", ls="--", lw=1, label="limit 0.5 rad/s")
        ax.set_yscale("log")
        ax.set_xlabel("t [s]")
        ax.set_title(f"{sc}: min over thetadot of max |thetadot_i| s.t. the task equality", fontsize=9)
        _legend(ax, fontsize=7)
    axs[0].set_ylabel("[rad/s]")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def fig_ablation(summaries, traces, path: Path, readings=READINGS) -> Path:
    plt = _plt()
    fig, axs = plt.subplots(1, 3, figsize=(15, 4))
    panels = (("self_motion", "mw", ("qp",)), ("circle", "ms", ("pi", "qp")), ("sine", "ms", ("pi", "qp")))
    for ax, (sc, idx, methods) in zip(axs, panels):
        for j, r in enumerate(readings):
            for m in methods:
                key = _k(r.name, sc, m)
                tr = traces.get(key)
                if tr is None:
                    continue
                ax.plot(
                    tr["time"],
                    tr[idx] / tr[idx][0],
                    color=f"C{j}",
                    ls="-" if m == "qp" else ":",
                    lw=1.2,
                    label=f"{r.name}, {m}" + _tag(summaries.get(key)),
                )
        ax.set_title(f"{sc}: {'m^w' if idx == 'mw' else 'm^s'} / initial (solid qp, dotted pi)", fontsize=9)
        ax.set_xlabel("t [s]")
        _legend(ax, fontsize=6)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def fig_base_twist(summaries, traces, extras, path: Path, scenario: str = "circle", method: str = "qp") -> Path:
    """The base twist of the no-target reading: plant vs the judge's prediction (target in) vs the
    controller's own model (target out), and the baseline's error for comparison."""
    plt = _plt()
    fig, axs = plt.subplots(1, 3, figsize=(15, 4))
    for r, ax in (("no-target", axs[0]), ("baseline", axs[1])):
        key = _k(r, scenario, method)
        tr = traces.get(key)
        ax.set_title(f"{key}: base angular velocity [rad/s]", fontsize=9)
        if tr is None or "base_twist_ctrl" not in tr:
            _note_missing(ax, key, summaries.get(key))
            continue
        t = tr["time"]
        for i, c in enumerate("xyz"):
            ax.plot(t, tr["base_twist"][:, 3 + i], color=f"C{i}", lw=2, alpha=0.5, label=f"plant w_{c}")
            ax.plot(t, tr["base_twist_pred"][:, 3 + i], color=f"C{i}", ls="--", lw=1, label=f"judge (target in) w_{c}")
            ax.plot(t, tr["base_twist_ctrl"][:, 3 + i], color=f"C{i}", ls=":", lw=1.5, label=f"controller model w_{c}")
        ax.set_xlabel("t [s]")
        _legend(ax, fontsize=6, ncol=3)
        tw = tr["base_twist"]
        peak = np.max(np.linalg.norm(tw, axis=1)) or 1.0
        axs[2].semilogy(
            t, np.linalg.norm(tw - tr["base_twist_ctrl"], axis=1) / peak + 1e-16, label=f"{r}: controller model"
        )
        axs[2].semilogy(
            t, np.linalg.norm(tw - tr["base_twist_pred"], axis=1) / peak + 1e-16, ls="--", label=f"{r}: judge"
        )
    axs[2].axhline(0.01, color="k", ls=":", lw=1, label="budget 1 %")
    axs[2].set_title("|predicted - plant| / peak |plant| (base twist)", fontsize=9)
    axs[2].set_xlabel("t [s]")
    _legend(axs[2], fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


# ======================================================================================
# the report
# ======================================================================================

FIGURES = {
    "fig3": ("fig3_stretch.png", "Fig. 3: manipulability as the arms stretch (analytical model)"),
    "fig4": ("fig4_self_motion.png", "Fig. 4: self-motion"),
    "fig5": ("fig5_alpha.png", "Fig. 5: alpha sweep on the circle"),
    "fig6": ("fig6_circle.png", "Fig. 6: circle, paths and normalized m^s"),
    "fig7": ("fig7_circle_rates.png", "Fig. 7: circle, joint rates"),
    "fig8": ("fig8_sine.png", "Fig. 8: sine, paths and normalized m^s"),
    "fig9": ("fig9_sine_rates.png", "Fig. 9: sine, joint rates"),
    "feasibility": ("feasibility.png", "Is the task feasible at 0.5 rad/s? (linear program along each run's path)"),
    "ablation": ("ablation_manipulability.png", "Ablation: normalized index per reading"),
    "base_twist": ("base_twist_no_target.png", "Predicted base twist: the no-target reading"),
}


def _figures(fig_dir: Path, summaries, traces, extras, sweep, readings=READINGS) -> tuple[dict, dict]:
    fig_dir.mkdir(parents=True, exist_ok=True)
    made, errors = {}, {}
    jobs = {
        "fig3": lambda p: fig3(sweep, p),
        "fig4": lambda p: fig4(
            summaries.get("baseline-self_motion-qp"),
            traces.get("baseline-self_motion-qp"),
            "baseline-self_motion-qp",
            p,
        ),
        "fig5": lambda p: fig5(summaries, traces, p),
        "fig6": lambda p: fig_paths(summaries, traces, "circle", "Fig. 6: circle", p),
        "fig7": lambda p: fig_rates(summaries, traces, "circle", "Fig. 7: circle, commanded joint rates", p),
        "fig8": lambda p: fig_paths(summaries, traces, "sine", "Fig. 8: sine", p),
        "fig9": lambda p: fig_rates(summaries, traces, "sine", "Fig. 9: sine, commanded joint rates", p),
        "feasibility": lambda p: fig_feasibility(summaries, traces, p),
        "ablation": lambda p: fig_ablation(summaries, traces, p, readings),
        "base_twist": lambda p: fig_base_twist(summaries, traces, extras, p),
    }
    for name, fn in jobs.items():
        p = fig_dir / FIGURES[name][0]
        try:
            fn(p)
            made[name] = str(p)
        except Exception as exc:  # noqa: BLE001 - a figure that cannot be drawn is reported, not fatal
            errors[name] = f"{type(exc).__name__}: {exc}"
    return made, errors


def _git() -> str:
    root = Path(__file__).resolve().parents[2]  # the repository
    try:
        rev = subprocess.run(
            ["git", "rev-parse", "--short", "HEAD"], cwd=root, capture_output=True, text=True, timeout=5
        ).stdout.strip()
        dirty = subprocess.run(
            ["git", "status", "--porcelain", "--untracked-files=no"],
            cwd=root,
            capture_output=True,
            text=True,
            timeout=5,
        ).stdout.strip()
        return (rev or "unknown") + (" (uncommitted changes)" if dirty else "")
    except (OSError, subprocess.SubprocessError):
        return "unknown"


def write_report(out_dir: Path, records: Mapping[str, Mapping], sweep: Mapping | None, settings: Mapping) -> Path:
    """Figures, report.md and report.json from run records (experiments.run_spec) and the sweep."""
    out_dir = Path(out_dir)
    summaries = {k: (r.get("summary") or {}) for k, r in records.items()}
    extras = {k: (r.get("extra") or {}) for k, r in records.items()}
    walls = {k: r.get("wall_s") for k, r in records.items()}
    traces = {}
    for k, r in records.items():
        try:
            tr = load_trace(r["out_dir"])
        except Exception:  # noqa: BLE001 - an unreadable trace is the same as none
            tr = None
        if tr is not None and len(tr.get("time", [])) > 1:
            traces[k] = tr
    names = settings.get("readings") or [r.name for r in READINGS]
    readings = tuple(r for r in READINGS if r.name in names) or READINGS
    t0 = time.perf_counter()
    made, fig_errors = _figures(out_dir / "figures", summaries, traces, extras, sweep, readings)
    fig_time = time.perf_counter() - t0
    claims = claims_table(summaries, extras, sweep, traces=traces)
    abl = ablation_table(summaries, extras, readings, traces=traces)
    runs = runs_table(summaries, extras, walls)
    exceptions = {k: r["error"] for k, r in records.items() if r.get("error")}

    L = []
    L.append(
        '# Reproduction of Xu, Luo, Wang, "Manipulability Optimization for Coordinated Motion Control of '
        'Multi-arm Space Robots"\n'
    )
    L.append(
        f"Generated {settings.get('finished')} by `mjspace paper {' '.join(settings.get('argv', []))}` "
        f"(mjspace at {settings.get('git')}). Mode: **{'quick' if settings.get('quick') else 'full'}**; "
        f"durations {settings.get('durations')} s; alphas {settings.get('alphas')}.\n"
    )
    n_ok = sum(_ok(s) for s in summaries.values())
    L.append(
        f"**Wall time of the whole reproduction: {settings.get('wall_s', float('nan')):.1f} s** on "
        f"{settings.get('jobs')} worker process(es) ({os.cpu_count()} CPUs seen); {len(records)} closed-loop runs "
        f"({n_ok} completed validly), the sum of their individual wall times "
        f"{sum(w for w in walls.values() if w):.1f} s; Fig. 3 sweep {_f(_get(sweep, 'data', 'wall_s'), '.1f')} s; "
        f"figures {fig_time:.1f} s. 1-min load average at start/end: "
        f"{_f(_get(settings, 'load_average', 'start'), 'g')}/{_f(_get(settings, 'load_average', 'end'), 'g')} "
        "(other processes on the machine inflate the wall times).\n"
    )
    failed = [r for r in runs if not r["valid"].startswith("yes")]
    if failed:
        L.append(
            f"**{len(failed)} run(s) did not complete validly** (see the runs table): "
            + "; ".join(f"`{r['run']}` {r['ended']}, {r['valid']}" for r in failed)
            + "\n"
        )
    if exceptions:
        L.append(
            "**Runs that raised an exception** (tracebacks in `runs/<key>/report_extra.json`): "
            + ", ".join(f"`{k}`" for k in exceptions)
            + "\n"
        )
    hashes = sorted({str(e.get("source_hash")) for e in extras.values() if e.get("source_hash")})
    models = sorted(
        {str(_get(sm, "plant", "model_hash")) for sm in summaries.values() if _get(sm, "plant", "model_hash")}
    )
    settings = {**settings, "source_hashes": hashes, "model_hashes": models}
    if len(hashes) > 1 or len(models) > 1:
        by = {}
        for k, sm in summaries.items():
            sig = (str(extras.get(k, {}).get("source_hash")), str(_get(sm, "plant", "model_hash")))
            by.setdefault(sig, []).append(k)
        groups = sorted(by.items(), key=lambda kv: -len(kv[1]))
        L.append(
            f"**Warning: the runs did not all use the same code**: {len(hashes)} distinct source hash(es) "
            f"and {len(models)} distinct MJCF model hash(es) (files changed on disk during the reproduction). "
            + "; ".join(
                f"source {h}, model {m}: {len(v)} run(s)" + (f" ({', '.join(v)})" if len(v) <= 5 else "")
                for (h, m), v in groups
            )
            + ".\n"
        )
    if fig_errors:
        L.append("**Figures that could not be drawn:** " + "; ".join(f"{k}: {v}" for k, v in fig_errors.items()) + "\n")

    L.append("## The paper's claims\n")
    L.append(
        "Every number below is computed from the runs' `summary.json` (and `report_extra.json`); "
        "'normalized' divides by the value at t = 0. The rules:\n"
    )
    for k, v in RULES.items():
        L.append(f"- **{k}**: {v}")
    L.append("")
    L.append(markdown_table(claims, ["claim", "figure", "ours", "agree", "why"]))

    L.append("## Figures\n")
    for name, (fname, caption) in FIGURES.items():
        if name in made:
            L.append(f"### {caption}\n\n![{caption}](figures/{fname})\n")
    L.append(_fig_notes(sweep))

    L.append("## Ablation: the paper's open readings\n")
    L.append(
        "Each column is one reading of a choice the paper leaves open, run on the same claims "
        "(durations as above). Readings: " + "; ".join(f"**{r.name}**: {r.label}" for r in readings) + ".\n"
    )
    L.append(
        "The summary's momentum check 'predicted base twist' is computed with the plant's judge, which always "
        "has the target, so it cannot see a controller whose model leaves the target out. The last row "
        "therefore recomputes the prediction with the controller's own momentum model "
        "(-H_bc^-1 H_mc thetadot at each recorded base pose, joint angles and rates, zero momentum; "
        "`experiments.controller_base_twist`) and compares it with the plant's base twist, relative to its "
        "peak, as the summary's check does. See the predicted-base-twist figure. In the base-frame reading "
        "the controller uses J_m and does not use its momentum model for the task, so the row shows what "
        "the unused model would predict.\n"
    )
    L.append(markdown_table(abl))

    L.append("## Every run\n")
    L.append(
        "`ended`/`valid` from summary.json (`ended`, `valid`, `invalid_reason`); `validation` is "
        'summary["validation"] (failed checks listed); base twist error as in the ablation.\n'
    )
    L.append(markdown_table(runs))
    L.append(
        f"Run folders: `runs/<run>/` under this directory. Package versions: "
        f"{_get(next(iter(summaries.values()), {}), 'versions', default='n/a')}.\n"
    )
    text = "\n".join(L)
    (out_dir / "report.md").write_text(text)
    (out_dir / "report.json").write_text(
        json.dumps(
            {
                "settings": dict(settings),
                "claims": claims,
                "ablation": abl,
                "runs": runs,
                "figures": made,
                "figure_errors": fig_errors,
                "exceptions": exceptions,
                "sweep": {k: v for k, v in (_get(sweep, "data") or {}).items() if k not in ("shapes",)} or sweep,
            },
            indent=2,
            default=str,
        )
        + "\n"
    )
    return out_dir / "report.md"


def _fig_notes(sweep) -> str:
    notes = [
        "Notes on the figures:",
        "- Fig. 3: m^s with u = +x (the stretching direction); base at the origin; W = diag(1/0.5). "
        "'continuation' follows one branch from the min-norm grasp at x = 1.5 m with min-norm Newton steps "
        "(continuous in x); 'min-norm per x' solves the paper's min |theta| grasp at each x and jumps between "
        "branches. The reach limit is where grasp_configuration raises UnreachableError (bisected).",
        "- Figs. 6, 8 (b) and Fig. 5 divide m^s by its value at t = 0; all methods start from the same grasp.",
        "- Figs. 7, 9 show the commanded rates; the dashed lines are +-0.5 rad/s.",
        "- A dotted red vertical line marks where a run stopped early.",
    ]
    return "\n".join(notes) + "\n"


def readme_section(out_dir: str | Path, repo_root: str | Path | None = None) -> str:
    """Markdown for the README: the main figures (links relative to the repo root) and the claims table."""
    out_dir = Path(out_dir).resolve()
    root = Path(repo_root).resolve() if repo_root else Path(__file__).resolve().parents[2]
    try:
        rel = out_dir.relative_to(root).as_posix()
    except ValueError:
        rel = os.path.relpath(out_dir, root).replace(os.sep, "/")
    rep = json.loads((out_dir / "report.json").read_text())
    st = rep["settings"]
    L = [
        "## Reproducing the paper\n",
        f"`mjspace paper --out {rel}{' --quick' if st.get('quick') else ''}` "
        f"({'quick' if st.get('quick') else 'full'} mode, {st.get('jobs')} processes, "
        f"{st.get('wall_s', 0):.0f} s wall) runs Figs. 3-9 and an ablation of the readings the paper leaves open, "
        f"and writes [{rel}/report.md]({rel}/report.md).\n",
    ]
    for name in ("fig3", "fig4", "fig6", "fig7", "fig8", "fig9", "fig5"):
        if name in rep.get("figures", {}):
            fname, cap = FIGURES[name]
            L.append(f"![{cap}]({rel}/figures/{fname})\n")
    L.append(markdown_table(rep["claims"], ["claim", "figure", "ours", "agree", "why"]))
    L.append(f"Rules for 'agree', the ablation and every run's verdict: [{rel}/report.md]({rel}/report.md).\n")
    return "\n".join(L)


# ======================================================================================
# driver
# ======================================================================================


def _snapshot_mjcf(dest: Path) -> Path:
    """Copy the MJCF files to `dest` and return the scene there: every run of one reproduction
    then simulates the same plant even if mjcf/ changes on disk meanwhile."""
    import shutil

    from ..sim.plant import DEFAULT_MODEL

    dest.mkdir(parents=True, exist_ok=True)
    for f in Path(DEFAULT_MODEL).parent.glob("*.xml"):
        shutil.copy2(f, dest / f.name)
    return dest / Path(DEFAULT_MODEL).name


def _loadavg() -> float | None:
    try:
        return round(os.getloadavg()[0], 2)
    except (OSError, AttributeError):
        return None


def reproduce(
    out: str | Path,
    quick: bool = False,
    jobs: int = 2,
    durations: dict | None = None,
    duration_scale: float = 1.0,
    alphas=None,
    readings=READINGS,
    sweep: bool = True,
    log=None,
    argv: list[str] | None = None,
) -> Path:
    """Run everything into `out` and write the report; returns the path of report.md.

    `durations` (scenario -> s) and `duration_scale` shorten runs (tests); `alphas` the Fig. 5
    sweep; `readings` the ablation (the first is the baseline).
    """
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    log = log or (lambda msg: None)
    load0 = _loadavg()
    t0 = time.perf_counter()
    specs: list[RunSpec] = plan(quick, durations, alphas, readings, duration_scale)
    dur = {s.scenario: s.override_dict()["trajectory.duration"] for s in specs}
    al = sorted(
        {
            float(s.override_dict().get("controller.alpha", 35.0))
            for s in specs
            if s.group == "alpha" or s.key == "baseline-circle-qp"
        }
    )
    log(f"mjspace paper: {len(specs)} runs + Fig. 3 sweep on {jobs} process(es) into {out}")
    model = _snapshot_mjcf(out / "mjcf")
    records, sw, interrupted = run_all(
        specs, out / "runs", jobs=jobs, quick=quick, sweep=sweep, log=log, model_path=model
    )
    (out / "fig3_sweep.json").write_text(json.dumps(sw, default=str) + "\n")
    wall = time.perf_counter() - t0
    settings = {
        "quick": quick,
        "jobs": jobs,
        "durations": dur,
        "alphas": al,
        "duration_scale": duration_scale,
        "readings": [r.name for r in readings],
        "wall_s": wall,
        "interrupted": interrupted,
        "load_average": {"start": load0, "end": _loadavg()},
        "finished": datetime.now(UTC).strftime("%Y-%m-%d %H:%M:%S UTC"),
        "git": _git(),
        "argv": list(argv or []),
    }
    path = write_report(out, records, sw, settings)
    log(f"wrote {path} (wall {wall:.1f} s)")
    if interrupted:
        raise KeyboardInterrupt
    return path


def load_records(out: str | Path) -> dict:
    """The run records of a report folder, read back from runs/<key>/{summary,report_extra}.json."""
    out = Path(out)
    records = {}
    for d in sorted((out / "runs").iterdir()) if (out / "runs").is_dir() else []:
        ex = d / "report_extra.json"
        if not ex.exists():
            continue
        rec = json.loads(ex.read_text())
        rec["out_dir"] = str(d)
        sp = d / "summary.json"
        rec["summary"] = (
            json.loads(sp.read_text())
            if sp.exists()
            else {"ended": "error", "valid": False, "invalid_reason": rec.get("error") or "no summary.json"}
        )
        records[rec.get("key", d.name)] = rec
    order = {k: i for i, k in enumerate(s.key for s in plan())}
    return dict(sorted(records.items(), key=lambda kv: order.get(kv[0], len(order))))


def rerender(out: str | Path) -> Path:
    """Rewrite report.md, report.json and the figures of an existing report folder from its run
    folders (nothing is run; the settings, wall time included, are those of the original)."""
    out = Path(out)
    old = json.loads((out / "report.json").read_text()) if (out / "report.json").exists() else {}
    sw_path = out / "fig3_sweep.json"
    sw = json.loads(sw_path.read_text()) if sw_path.exists() else None
    if sw is None and "continuation" in (old.get("sweep") or {}):  # older folders kept it only in report.json
        sw = {"ok": True, "data": old["sweep"]}
    settings = dict(old.get("settings") or {"quick": None, "jobs": None, "wall_s": float("nan")})
    settings["rerendered"] = datetime.now(UTC).strftime("%Y-%m-%d %H:%M:%S UTC")
    return write_report(out, load_records(out), sw, settings)


class _Parser(argparse.ArgumentParser):
    def error(self, message):
        from ..errors import ConfigError

        raise ConfigError("mjspace paper", message, "see `mjspace paper --help`")


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv[:1] == ["--"]:  # `mjspace paper -- --quick`: the CLI's REMAINDER passes the separator on
        argv = argv[1:]
    p = _Parser(
        prog="mjspace paper",
        description="Reproduce the paper's experiments (Figs. 3-9) and an ablation "
        "of its open readings into a report folder.",
    )
    p.add_argument("--out", type=Path, default=None, help="report folder (default: runs/paper-<UTC time>)")
    p.add_argument("--quick", action="store_true", help="short runs (2 s each) and a 3-point alpha sweep")
    p.add_argument("--jobs", type=int, default=2, help="worker processes (default 2; 1 runs in this process)")
    p.add_argument("--duration-scale", type=float, default=1.0, help=argparse.SUPPRESS)
    p.add_argument("--no-ablation", action="store_true", help="only the paper's own runs")
    p.add_argument("--quiet", action="store_true", help="no progress lines")
    p.add_argument(
        "--report-only",
        action="store_true",
        help="rewrite the report and figures of an existing --out folder from its runs (runs nothing)",
    )
    from ..errors import ConfigError

    try:
        args = p.parse_args(argv)
        if args.jobs < 1:
            raise ConfigError("--jobs", f"{args.jobs} is not a positive integer", ">= 1")
        if not (args.duration_scale > 0 and math.isfinite(args.duration_scale)):
            raise ConfigError("--duration-scale", f"{args.duration_scale}", "> 0")
    except ConfigError as exc:
        print(f"mjspace: error: {exc}", file=sys.stderr)
        return 2
    if args.report_only:
        if args.out is None or not (args.out / "runs").is_dir():
            print("mjspace: error: --report-only needs --out DIR of an earlier `mjspace paper`", file=sys.stderr)
            return 2
        print(f"report: {rerender(args.out)}")
        return 0
    out = args.out or Path("runs") / f"paper-{datetime.now(UTC).strftime('%Y%m%dT%H%M%SZ')}"
    log = (lambda m: None) if args.quiet else (lambda m: print(m, file=sys.stderr, flush=True))
    try:
        path = reproduce(
            out,
            quick=args.quick,
            jobs=args.jobs,
            duration_scale=args.duration_scale,
            readings=READINGS[:1] if args.no_ablation else READINGS,
            log=log,
            argv=argv,
        )
    except KeyboardInterrupt:
        print(f"mjspace paper: interrupted; the report of what finished is in {out}", file=sys.stderr)
        return 130
    rep = json.loads((path.parent / "report.json").read_text())
    print(f"report: {path}")
    print(f"wall time: {rep['settings']['wall_s']:.1f} s")
    return 1 if rep.get("exceptions") else 0
