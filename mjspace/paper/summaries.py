"""Reading run summaries (summary.json dicts) for the report: safe lookups, normalised indices,
run keys, the verdict and short formatting. Pure functions; nothing is run here."""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np

__all__ = [
    "get",
    "norm_mean",
    "norm_final",
    "is_ok",
    "why_not",
    "pct",
    "fmt",
    "run_key",
    "alpha_runs",
    "window_means",
    "ended_early",
    "extra",
    "tag",
]


def get(d: Any, *path: str, default: Any = None) -> Any:
    """d[path[0]][path[1]]...; `default` where a level is missing or not a mapping."""
    for p in path:
        if not isinstance(d, Mapping) or p not in d:
            return default
        d = d[p]
    return d


def norm_mean(s: Mapping | None, index: str) -> float | None:
    """Time-mean of m(t)/m(0) for index 'mw' or 'ms' from a summary."""
    mean, init = get(s, "manipulability", index, "mean"), get(s, "manipulability", index, "initial")
    if mean is None or not init:
        return None
    return mean / init


def norm_final(s: Mapping | None, index: str) -> float | None:
    """m(T)/m(0) for index 'mw' or 'ms' from a summary."""
    return get(s, "manipulability", index, "final_over_initial")


def passed(s: Mapping) -> bool:
    """The run's verdict (summary.json "verdict": PASS only if completed, welds held, no fault and
    every validation check passed); summaries written before the verdict existed carry "valid"."""
    return s.get("verdict") == "PASS" if "verdict" in s else bool(s.get("valid"))


def reasons(s: Mapping) -> str:
    """Why a run did not PASS (summary.json "failed"; older summaries: "invalid_reason")."""
    return "; ".join(s.get("failed") or []) if "verdict" in s else str(s.get("invalid_reason"))


def is_ok(s: Mapping | None) -> bool:
    """The run completed and PASSed."""
    return s is not None and bool(s) and s.get("ended") == "completed" and passed(s)


def why_not(key: str, s: Mapping | None) -> str:
    """'' for a completed run that PASSes; otherwise how it ended and why it FAILs (or 'not run')."""
    if not s:
        return f"{key}: not run"
    if is_ok(s):
        return ""
    stop = s.get("stopped_at") or {}
    where = f" at t = {stop['time']:.3f} s" if stop.get("time") is not None else ""
    return f"{key}: ended {s.get('ended')!r}{where}, FAIL ({reasons(s)})"


def pct(x: float | None, digits: int = 1) -> str:
    """x as a signed percentage, 'n/a' for None."""
    return "n/a" if x is None else f"{100 * x:+.{digits}f} %"


def fmt(x: float | None, spec: str = ".3g") -> str:
    """format(x, spec); 'n/a' for None and non-finite floats."""
    return "n/a" if x is None or (isinstance(x, float) and not math.isfinite(x)) else format(x, spec)


def run_key(reading: str, scenario: str, method: str, suffix: str = "") -> str:
    """The key of a run in a reproduction (experiments.plan): '<reading>-<scenario>-<method>[suffix]'."""
    return f"{reading}-{scenario}-{method}{suffix}"


def alpha_runs(summaries: Mapping[str, Mapping], reading: str = "baseline") -> list[tuple[float, str]]:
    """(alpha, key) of the circle/qp runs of a reading, sorted by alpha."""
    out = []
    for key, s in summaries.items():
        if key == run_key(reading, "circle", "qp") or key.startswith(run_key(reading, "circle", "qp") + "-alpha="):
            a = get(s, "parameters", "controller", "alpha")
            if a is None and "-alpha=" in key:
                a = float(key.split("-alpha=")[1])
            if a is not None:
                out.append((float(a), key))
    return sorted(out)


def window_means(traces: Mapping | None, keys: list[str], index: str) -> tuple[float | None, dict]:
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


def ended_early(s: Mapping | None) -> bool:
    """The run is missing or did not complete."""
    return not s or s.get("ended") != "completed"


def extra(extras: Mapping | None, key: str, name: str) -> Any:
    """extras[key][name] (report_extra.json figures), None where missing."""
    return get(extras or {}, key, name)


def tag(s: Mapping | None) -> str:
    """Short legend suffix for a run that did not complete or FAILs."""
    if is_ok(s):
        return ""
    stop = (s or {}).get("stopped_at") or {}
    return f" [{(s or {}).get('ended', 'not run')}" + (
        f" at {stop['time']:.2f} s]" if stop.get("time") is not None else "]"
    )
