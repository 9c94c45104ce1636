"""Inputs for the report's tables: synthetic summaries (the shape of summary.json; only the keys
the tables read), the paper-like set and its variations, and the committed Fig. 3 sweep.

The expected tables (tests/data/claims_golden.json) were computed from these inputs by the
report code before the claims became data (commit 813855b)."""

from __future__ import annotations

import copy
import json
from pathlib import Path

import numpy as np

READING_NAMES = ("baseline", "position-only", "base-frame", "no-target", "second-grasp")


def summary(scenario, method, *, ms_mean=1.0, mw_final=1.0, max_cmd=0.4, err=1e-4, ended="completed",
            valid=True, reason=None, alpha=35.0, relaxed=0, violations=0, passed=True, max_actual=None,
            fallback=0):
    return {
        "scenario": scenario, "controller": method, "ended": ended, "valid": valid, "invalid_reason": reason,
        "stopped_at": None if ended == "completed" else {"step": 3, "time": 0.03, "cause": reason},
        "parameters": {"controller": {"alpha": alpha, "normalize_gradient": True}, "trajectory": {"duration": 2.0}},
        "steps": 100,
        "manipulability": {"ms": {"initial": 2.0, "mean": 2.0 * ms_mean, "final_over_initial": ms_mean},
                           "mw": {"initial": 1.0, "mean": mw_final, "final_over_initial": mw_final}},
        "tracking": {"position_m": {"max": err, "rms": err / 2}},
        "joint_rates": {"limit": 0.5, "max_commanded": max_cmd,
                        "max_actual": max_cmd if max_actual is None else max_actual,
                        "commanded_limit_violations": violations, "actual_limit_violations": 0},
        "solver": {"relaxed_steps": relaxed, "status_counts": {"fallback": fallback} if fallback else {}},
        "validation": {"passed": passed, "checks": [
            {"name": "predicted base twist (relative to its peak)", "value": 1e-4 if passed else 0.5,
             "budget": 0.01, "passed": passed}]},
    }


def paper_like() -> dict:
    """Summaries where every claim of the paper holds."""
    s = {"baseline-self_motion-qp": summary("self_motion", "qp", mw_final=1.7676)}
    for sc in ("circle", "sine"):
        s[f"baseline-{sc}-pi"] = summary(sc, "pi", ms_mean=0.95, max_cmd=0.9, violations=40)
        s[f"baseline-{sc}-gp"] = summary(sc, "gp", ms_mean=1.00, max_cmd=0.8, violations=30)
        s[f"baseline-{sc}-qp"] = summary(sc, "qp", ms_mean=1.10, max_cmd=0.5)
    for a, v in ((0.0, 0.96), (20.0, 1.09), (50.0, 1.11)):
        s[f"baseline-circle-qp-alpha={a:g}"] = summary("circle", "qp", ms_mean=v, alpha=a)
    return s


def ours_like() -> tuple[dict, dict]:
    """Summaries and extras shaped like this repository's own full-pose runs (claims partly hold)."""
    s = paper_like()
    s["baseline-self_motion-qp"] = summary("self_motion", "qp", mw_final=1.1591)
    s["baseline-circle-qp"] = summary("circle", "qp", ms_mean=0.766, max_cmd=0.5, max_actual=0.6, relaxed=803,
                                      err=0.0917, fallback=2)
    s["baseline-sine-qp"] = summary("sine", "qp", ms_mean=0.8071, max_cmd=0.5, max_actual=0.649, relaxed=860,
                                    err=0.311)
    s["baseline-sine-pi"] = summary("sine", "pi", ms_mean=0.8076, max_cmd=34.9, violations=900, err=0.00996)
    s["baseline-sine-gp"] = summary("sine", "gp", ms_mean=0.8269, max_cmd=44.2, violations=950, err=0.0108)
    s["baseline-circle-qp-alpha=0"] = summary("circle", "qp", ms_mean=0.7650, alpha=0.0)
    extras = {
        "baseline-self_motion-qp": {"index_trend_end_per_s": 2.74e-5},
        "baseline-circle-qp": {"relaxed_fraction": 0.803, "infeasible_fraction": 0.8,
                               "min_max_rate_initial": 0.466, "min_max_rate_max": 81.382},
        "baseline-sine-qp": {"relaxed_fraction": 0.717, "infeasible_fraction": 0.71,
                             "min_max_rate_initial": 0.543, "min_max_rate_max": 246.397},
    }
    return s, extras


def with_readings(s: dict) -> dict:
    out = dict(s)
    for r in READING_NAMES[1:]:
        for k, v in s.items():
            if k.startswith("baseline-") and "alpha" not in k and "-gp" not in k:
                out[k.replace("baseline-", r + "-", 1)] = copy.deepcopy(v)
    return out


def sweep(data: Path) -> dict:
    """The Fig. 3 sweep of the committed report (runs/paper/fig3_sweep.json, copied beside the tests)."""
    return {"ok": True, "data": json.loads((data / "fig3_sweep.json").read_text())["data"]}


def cases(data: Path) -> dict:
    """name -> (summaries, extras, sweep, traces) for the claims table; name -> (summaries, extras) for
    the ablation and runs tables."""
    s0 = paper_like()
    b = copy.deepcopy(s0)
    b["baseline-circle-qp"]["manipulability"]["ms"]["mean"] = 2.0 * 0.9
    b["baseline-self_motion-qp"]["manipulability"]["mw"]["final_over_initial"] = 1.05
    b["baseline-sine-qp"]["joint_rates"].update(max_commanded=0.7, commanded_limit_violations=5)
    b["baseline-circle-pi"]["joint_rates"]["max_commanded"] = 0.4
    f = copy.deepcopy(s0)
    f["baseline-sine-gp"] = summary("sine", "gp", ended="fault", valid=False, reason="weld torn", err=0.2)
    del f["baseline-self_motion-qp"]
    e = copy.deepcopy(s0)
    e["baseline-circle-qp"].update(ended="fault", valid=False, invalid_reason="weld torn",
                                   stopped_at={"step": 100, "time": 1.0, "cause": "weld torn"})
    e["baseline-circle-qp"]["manipulability"]["ms"].update(mean=1.8, initial=2.0)
    e["baseline-circle-pi"]["manipulability"]["ms"].update(mean=0.36, initial=2.0)
    e["baseline-circle-gp"]["manipulability"]["ms"].update(mean=0.36, initial=2.0)
    t_long, t_short = np.linspace(0, 10, 1001), np.linspace(0, 1, 101)
    traces = {"baseline-circle-pi": {"time": t_long, "ms": np.where(t_long <= 1, 2.0, 0.2)},
              "baseline-circle-gp": {"time": t_long, "ms": np.where(t_long <= 1, 2.0, 0.2)},
              "baseline-circle-qp": {"time": t_short, "ms": np.full(101, 1.8)}}
    ours, ours_extras = ours_like()
    sw = sweep(data)
    flat = copy.deepcopy(sw)
    flat["data"]["continuation"]["mw"] = np.ones(len(flat["data"]["continuation"]["mw"])).tolist()
    claims = {
        "paper_like": (s0, None, None, None),
        "changed": (b, None, None, None),
        "failed_missing": (f, None, None, None),
        "early_stop": (e, None, None, traces),
        "early_stop_no_traces": (e, None, None, None),
        "ours_like": (ours, ours_extras, sw, None),
        "flat_sweep": ({}, None, flat, None),
        "failed_sweep": ({}, None, {"ok": False, "error": "Traceback\nRuntimeError: no reach limit"}, None),
    }
    abl_extras = {"no-target-circle-qp": {"base_twist_err_controller_model": 0.8, "base_twist_err_judge": 1e-4},
                  **ours_extras}
    tables = {"paper_like": (with_readings(s0), abl_extras), "ours_like": (with_readings(ours), abl_extras),
              "failed_missing": (with_readings(f), None)}
    return {"claims": claims, "tables": tables}
