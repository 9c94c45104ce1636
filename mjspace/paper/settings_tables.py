"""The report's tables beyond the paper's own: every claim in both settings (MuJoCo closed loop and
kinematic plant) and the conclusions that change, the sensitivity of the ranking, the 76.76 % search.

Pure functions of the run summaries, extras and traces, like the claims table.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from ..sim.validation import FAIL, PASS
from .claims import METHODS, PAPER_SELF_MOTION_GAIN, rules_preamble
from .diagnostics import SEARCH_TIMES
from .readings import KINEMATIC_PERIOD, SENSITIVITY
from .summaries import fmt, get, is_ok, norm_final, norm_mean, pct, reasons, run_key
from .tables import markdown_table

__all__ = [
    "both_settings_table",
    "setting_changes",
    "divergence",
    "sensitivity_table",
    "search_table",
    "closest_text",
    "verdict_word",
    "both_settings_section",
    "sensitivity_section",
    "search_section",
    "readme_claims",
    "CHANGE_TOL",
    "NEAR_SINGULAR",
]


CHANGE_TOL = 0.01  # m^s/m^s(0) of two settings "agree" while they differ by <= 1 % of the closed loop's value
NEAR_SINGULAR = 0.02  # sigma_min(J) below which a run is said to pass a near-singularity


def verdict_word(agree: str) -> str:
    """'yes (runs FAIL)' -> 'yes': the verdict word of an agree cell."""
    return str(agree).split(" ")[0]


def both_settings_table(closed: list[dict], kinematic: list[dict]) -> list[dict]:
    """One row per claim with the closed-loop and the kinematic result and verdict side by side.

    `closed`, `kinematic`: claims_table rows of the baseline and the "kinematic" reading (same ids).
    """
    kin = {r["id"]: r for r in kinematic}
    rows = []
    for r in closed:
        k = kin.get(r["id"], {})
        same_model = r["id"] == "fig3"  # analytical model only: no plant in it
        why = "; ".join(
            x
            for x in (
                f"closed loop: {r['why']}" if r.get("why") else "",
                f"kinematic: {k['why']}" if k.get("why") and not same_model else "",
            )
            if x
        )
        rows.append(
            {
                "id": r["id"],
                "claim": r["claim"],
                "figure": r["figure"],
                "closed loop": r["ours"],
                "agree": r["agree"],
                "kinematic": "the same (analytical model, no plant)" if same_model else k.get("ours", "not run"),
                "agree (kinematic)": r["agree"] if same_model else k.get("agree", "undecided"),
                "why": why,
            }
        )
    return rows


def _runs_of_claim(cid: str) -> list[tuple[str, str]]:
    """(scenario, method) pairs whose runs decide a claim."""
    if cid == "self_motion":
        return [("self_motion", "qp")]
    if cid == "alpha":
        return [("circle", "qp")]
    if cid == "track":
        return [(sc, m) for sc in ("circle", "sine") for m in METHODS]
    sc = cid.split("_")[-1]
    return [(sc, m) for m in METHODS] if sc in ("circle", "sine") else []


def divergence(tr_a: Mapping, tr_b: Mapping, index: str, tol: float = CHANGE_TOL) -> float | None:
    """First time [s] at which m/m(0) of run b leaves run a's by more than `tol` (relative), on a's
    sample times; None if they agree over the time both cover."""
    ta, tb = np.asarray(tr_a["time"], float), np.asarray(tr_b["time"], float)
    ma, mb = np.asarray(tr_a[index], float), np.asarray(tr_b[index], float)
    sel = ta <= min(ta[-1], tb[-1]) + 1e-9
    a, b = ma[sel] / ma[0], np.interp(ta[sel], tb, mb / mb[0])
    off = np.abs(b - a) > tol * np.abs(a)
    return float(ta[sel][np.argmax(off)]) if off.any() else None


def _run_contrast(sc: str, m: str, summaries, traces) -> str:
    """How one run differs between the settings: where m^s parts, sigma_min there, peak rates."""
    ka, kb = run_key("baseline", sc, m), run_key("kinematic", sc, m)
    sa, sb = summaries.get(ka), summaries.get(kb)
    ta, tb = (traces or {}).get(ka), (traces or {}).get(kb)
    index = "mw" if sc == "self_motion" else "ms"
    peak = (
        f"peak |thetadot| {fmt(get(sa, 'joint_rates', 'max_actual'), '.3g')} (closed loop) / "
        f"{fmt(get(sb, 'joint_rates', 'max_actual'), '.3g')} (kinematic) rad/s"
    )
    if ta is None or tb is None:
        return f"{sc}/{m}: {peak}; no traces to compare"
    t = divergence(ta, tb, index)
    if t is None:
        return f"{sc}/{m}: m^{index[1]}/m^{index[1]}(0) within {CHANGE_TOL:.0%} throughout; {peak}"
    sig = np.asarray(ta["sigma_min"], float)
    tt = np.asarray(ta["time"], float)
    win = (tt >= t - 0.5) & (tt <= t + 0.1)
    s_win = float(sig[win].min()) if win.any() else float("nan")
    near = (
        f"the closed loop passes sigma_min(J) = {s_win:.2g} there (near-singular: the servo's lag picks the path)"
        if s_win < NEAR_SINGULAR
        else f"sigma_min(J) >= {s_win:.2g} there (no near-singularity)"
    )
    return f"{sc}/{m}: m^{index[1]}/m^{index[1]}(0) within {CHANGE_TOL:.0%} until t = {t:.2f} s; {near}; {peak}"


def setting_changes(rows: list[dict], summaries: Mapping[str, Mapping], traces: Mapping | None = None) -> list[dict]:
    """The claims whose verdict differs between the closed loop and the kinematic plant, each with
    the measured contrast of the runs that decide it (both_settings_table rows in)."""
    out = []
    for r in rows:
        if r["id"] == "fig3" or verdict_word(r["agree"]) == verdict_word(r["agree (kinematic)"]):
            continue
        out.append(
            {
                "claim": r["claim"],
                "closed loop": r["agree"],
                "kinematic": r["agree (kinematic)"],
                "what differs": "; ".join(_run_contrast(sc, m, summaries, traces) for sc, m in _runs_of_claim(r["id"])),
            }
        )
    return out


def sensitivity_table(summaries: Mapping[str, Mapping]) -> list[dict]:
    """The circle and sine comparison of pi, gp, qp (time-mean m^s/m^s(0)) at the default plant, each
    SENSITIVITY setting and on the kinematic plant, with the ranking and the QP's tracking."""

    def key_of(prefix: str, stand_in: bool):
        """Run key of (scenario, method) in a setting; pi's default run stands in where pi cannot see it."""
        return lambda sc, m: run_key("baseline", sc, m) if stand_in and m == "pi" else run_key(prefix, sc, m)

    settings = [("default", "10 ms servos, 0.5 rad/s (the default)", key_of("baseline", False))]
    settings += [(sv.name, sv.label, key_of(f"sens-{sv.name}", not sv.affects_pi)) for sv in SENSITIVITY]
    label = f"kinematic plant (ideal servos, {KINEMATIC_PERIOD * 1e3:g} ms control period)"
    settings.append(("kinematic", label, key_of("kinematic", False)))
    rows = []
    for sc in ("circle", "sine"):
        ref_rank = None
        for name, label, key in settings:
            ss = {m: summaries.get(key(sc, m)) for m in METHODS}
            own = [m for m in METHODS if name in ("default", "kinematic") or not key(sc, m).startswith("baseline-")]
            if all(ss[m] is None for m in own):  # not run (a default stand-in alone is no row)
                continue
            nm = {m: norm_mean(ss[m], "ms") for m in METHODS}
            have = all(v is not None for v in nm.values())
            v = {m: float(x) if x is not None else float("nan") for m, x in nm.items()}
            rank = " > ".join(sorted(METHODS, key=lambda m: -v[m])) if have else "n/a"
            if name == "default":
                ref_rank = rank
            err = get(ss["qp"], "tracking", "position_m", "max")
            bad = [m for m in METHODS if not is_ok(ss[m])]
            rows.append(
                {
                    "scenario": sc,
                    "setting": label,
                    **{
                        m: fmt(nm[m], ".4f") + (" (= default)" if m == "pi" and name.startswith("rate") else "")
                        for m in METHODS
                    },
                    "QP - pi": fmt(v["qp"] - v["pi"], "+.4f") if have else "n/a",
                    "QP - gp": fmt(v["qp"] - v["gp"], "+.4f") if have else "n/a",
                    "ranking": rank
                    + (
                        ""
                        if name == "default" or ref_rank is None
                        else (" (as default)" if rank == ref_rank else " (differs)")
                    ),
                    "QP max err [mm]": fmt(None if err is None else 1e3 * err, ".3g"),
                    "QP relaxed steps": fmt(get(ss["qp"], "solver", "relaxed_steps"), "d")
                    if get(ss["qp"], "solver", "relaxed_steps") is not None
                    else "n/a",
                    "verdict": "all PASS" if not bad else "FAIL: " + ", ".join(bad),
                }
            )
    return rows


def search_table(summaries: Mapping[str, Mapping], extras: Mapping[str, Mapping]) -> tuple[list[dict], dict]:
    """The 76.76 % search: one row per search run (m^w gain at SEARCH_TIMES and at the run's end, the
    end trend) and the closest readings: at the packaged 10 s, at any time read, among converged runs."""
    rows, cands = [], []
    for key, s in summaries.items():
        if not key.startswith("search-"):
            continue
        ex = extras.get(key) or {}
        c = get(s, "parameters", "controller") or {}
        trend = ex.get("index_trend_end_per_s")
        row = {
            "readings": key[len("search-") :].rsplit("-", 1)[0].replace("+", " + "),
            "gradient": "log m^w" if c.get("normalize_gradient") else "m^w",
            "alpha": fmt(c.get("alpha"), "g"),
        }
        times = [(T, (ex.get("index_at") or {}).get(f"{T:g}")) for T in SEARCH_TIMES]
        end = (get(s, "sim_time"), norm_final(s, "mw"))
        for T, v in times:
            row[f"gain at {T:g} s"] = pct(None if v is None else v - 1, 1)
        row["gain at the end"] = pct(None if end[1] is None else end[1] - 1, 1)
        row["m^w/m^w(0) trend at end [1/s]"] = fmt(trend, ".2g")
        row["verdict"] = PASS if is_ok(s) else f"{FAIL}: {reasons(s)}"
        rows.append(row)
        if not is_ok(s):
            continue
        for (T, v), at_end in [*((tv, False) for tv in times), (end, True)]:
            if v is not None and T is not None:
                miss = abs((v - 1) / PAPER_SELF_MOTION_GAIN - 1)
                cands.append(
                    {
                        "run": key,
                        "readings": row["readings"],
                        "gradient": row["gradient"],
                        "alpha": row["alpha"],
                        "time_s": float(T),
                        "gain": v - 1,
                        "relative_miss": miss,
                        "within_10pct": miss <= 0.10,
                        "trend_end_per_s": trend,
                        "at_end": at_end,
                    }
                )

    def best(sel):
        return min(sel, key=lambda c: c["relative_miss"]) if sel else None

    converged = [
        c for c in cands if c["at_end"] and c["trend_end_per_s"] is not None and abs(c["trend_end_per_s"]) < 1e-3
    ]
    closest = {
        "at_10s": best([c for c in cands if abs(c["time_s"] - 10.0) < 1e-9]),
        "any_time": best(cands),
        "converged": best(converged),
        # every run whose end value (converged or not) is within 10 % of the paper's
        "within_10pct_at_end": sorted(
            (c for c in cands if c["at_end"] and c["within_10pct"]), key=lambda c: c["relative_miss"]
        ),
    }
    return rows, closest


def closest_text(closest: dict) -> list[str]:
    out = []
    for what, label in (
        ("at_10s", "at the packaged 10 s"),
        ("any_time", "at any searched time"),
        ("converged", "among runs that converged (m^w/m^w(0) changing < 1e-3 /s at the end)"),
    ):
        c = closest.get(what)
        if not c:
            out.append(f"- {label}: no run")
            continue
        out.append(
            f"- {label}: **{c['readings']}**, {c['gradient']}, alpha = {c['alpha']}, t = {c['time_s']:g} s: "
            f"{pct(c['gain'], 2)} ({'within' if c['within_10pct'] else 'outside'} 10 % of +76.76 %; "
            f"trend at the run's end {fmt(c['trend_end_per_s'], '.2g')} /s)"
        )
    within = closest.get("within_10pct_at_end") or []
    out.append(
        "- every run ending within 10 % of +76.76 %: "
        + (
            "; ".join(
                f"{c['readings']}, {c['gradient']}, alpha = {c['alpha']}: {pct(c['gain'], 2)} at {c['time_s']:g} s"
                for c in within
            )
            if within
            else "none"
        )
    )
    return out


def both_settings_section(both: list[dict], changes: list[dict]) -> list:
    """The claims table in both settings and the conclusions that change (replaces the one-setting table)."""
    L = rules_preamble()
    L.append(
        "Each claim in two settings: the **closed loop** (MuJoCo plant, 10 ms joint-rate servos, welds) and the "
        "**kinematic** plant, the paper's own kind of simulation (the commanded rates integrated exactly, the base "
        f'moved by Eq. 4; `plant.kind = "kinematic"`; the controller every {KINEMATIC_PERIOD * 1e3:g} ms, where its '
        "zero-order hold has converged), each with its own verdict by the same rule.\n"
    )
    cols = ["claim", "figure", "closed loop", "agree", "kinematic", "agree (kinematic)", "why"]
    L.append(markdown_table(both, cols))
    L.append("### Conclusions that change between the settings\n")
    L.append(
        "A claim is listed when its verdict differs. For each run that decides it: the time at which the two "
        f"settings' normalised index first differ by more than {CHANGE_TOL:.0%}, the closed loop's smallest "
        f"sigma_min(J) in the 0.5 s before (below {NEAR_SINGULAR} counts as a near-singularity, where the servo's "
        "lag can pick another path), and the peak joint rates.\n"
    )
    L.append(markdown_table(changes) if changes else "No verdict changes between the settings.\n")
    return L


def sensitivity_section(sens: list[dict]) -> list:
    if not sens:
        return []
    return [
        "## Sensitivity: the ranking at other servo bandwidths and rate limits\n",
        "Time-mean m^s/m^s(0) of each method on the circle and the sine (durations as above), at the default "
        "plant, at two more servo time constants (5 ms at a 0.25 ms RK4 step, 20 ms), at two more rate limits "
        "(pi does not see the limit: its default run stands in), and on the kinematic plant. 'ranking' orders "
        "the methods by that mean.\n",
        markdown_table(sens),
    ]


def search_section(search: list[dict], closest: dict) -> list:
    if not search:
        return []
    L = [
        "## The 76.76 %: searching the open readings\n",
        "Self-motion (target held at [2.5, 0, 0] m) on the kinematic plant (controller every 10 ms) under every "
        "combination of the ablation's readings, with the gradient of log m^w (alpha 30; 10 and 100 on the "
        "single readings) or of m^w itself (alpha 35, the paper's circle value); m^w/m^w(0) is read at "
        + ", ".join(f"{T:g}" for T in SEARCH_TIMES)
        + " s along each run and at its end (the duration is open too). With the no-target reading m^w is the "
        "controller's own index (its model without the target). The default reading is unchanged. Closest to "
        "the paper's +76.76 %:\n",
    ]
    L += closest_text(closest)
    L.append("")
    L.append(markdown_table(search))
    return L


def readme_claims(rep: Mapping) -> list:
    """The claims in both settings (or the closed loop alone), which verdicts hold in both, the search."""
    both = rep.get("claims_both") or []
    if not both:
        return [markdown_table(rep["claims"], ["claim", "figure", "ours", "agree", "why"])]
    L = [markdown_table(both, ["claim", "figure", "closed loop", "agree", "kinematic", "agree (kinematic)"])]
    same = [r["claim"] for r in both if verdict_word(r["agree"]) == verdict_word(r["agree (kinematic)"])]
    diff = [
        f"{r['claim']} ({r['agree']} closed loop, {r['agree (kinematic)']} kinematic)"
        for r in both
        if verdict_word(r["agree"]) != verdict_word(r["agree (kinematic)"])
    ]
    L.append(f"**Same verdict in both settings** ({len(same)} of {len(both)}): " + "; ".join(same) + ".\n")
    L.append("**Verdict changes with the setting**: " + ("; ".join(diff) if diff else "none") + ".\n")
    close = get(rep, "search_7676", "closest") or {}
    if close:
        L.append("**The 76.76 % search** (kinematic plant; details in the report):\n")
        L += closest_text(close) + [""]
    return L
