"""summary.json: how well a run went, computed from its per-step trace."""

from __future__ import annotations

import functools
import math
import platform
from importlib import metadata
from typing import TYPE_CHECKING

import numpy as np

from ..control.clearance import CLEARANCE_RANGE
from ..control.pieces.joint_limits import range_margin
from ..control.pieces.rate_limit import beyond_limit
from .trace import row_blocks
from .validation import checks_passed, validate_trace, verdict

if TYPE_CHECKING:
    from .loop import RunResult, Simulation

__all__ = ["build_summary", "package_versions", "SUMMARY_VERSION"]

SUMMARY_VERSION = 1
# what a kinematic plant's "welds" and momentum figures are
CLOSURE_MEANING = (
    "kinematic plant: closure error, end effector 1 against its grasp frame on the target carried by end effector 0"
)
KINEMATIC_MOMENTUM = "MuJoCo's mj_subtreeVel at the kinematic state"
# The plant's joint rates follow the commands through the servos (lag, overshoot): an actual
# rate counts as beyond the limit 1 % past it, a figure apart from the commanded count.
ACTUAL_MARGIN = 0.01

PACKAGES = ("mjspace", "mujoco", "numpy", "scipy", "osqp", "mcap", "rerun-sdk", "daqp")


def package_versions() -> dict[str, str]:
    """The versions of Python and of PACKAGES, as installed when this process first asked."""
    return dict(_package_versions())


@functools.cache
def _package_versions() -> dict[str, str]:
    # Once a process: the metadata lookups cost about 60 ms (each reads and parses a METADATA
    # file), 12 % of a 2 s paper run, and the modules a process has imported cannot change.
    out = {"python": platform.python_version()}
    for p in PACKAGES:
        try:
            out[p] = metadata.version(p)
        except metadata.PackageNotFoundError:
            out[p] = "not installed"
    return out


def _f(x) -> float | None:
    """JSON-safe float (NaN and inf become None)."""
    x = float(x)
    return x if math.isfinite(x) else None


def _stats(x: np.ndarray) -> dict:
    x = np.asarray(x, dtype=float)
    if x.size == 0:
        return {}
    return {
        "initial": _f(x[0]),
        "final": _f(x[-1]),
        "min": _f(np.nanmin(x)),
        "max": _f(np.nanmax(x)),
        "mean": _f(np.nanmean(x)),
        "final_over_initial": _f(x[-1] / x[0]) if x[0] else None,
    }


def _err(x: np.ndarray) -> dict:
    x = np.asarray(x, dtype=float)
    x = x[np.isfinite(x)]
    if x.size == 0:
        return {"max": None, "rms": None}
    return {"max": _f(x.max()), "rms": _f(np.sqrt(np.mean(x**2)))}


def _feasibility(r: np.ndarray, limit: float) -> dict | None:
    """Smallest rate limit meeting the equality, per step (only with controller.feasibility_lp)."""
    r = r[np.isfinite(r)] if r.size else r
    if r.size == 0:
        return None
    return {
        "min_max_rate_median": _f(np.median(r)),
        "min_max_rate_max": _f(r.max()),
        "fraction_infeasible_at_limit": _f(np.mean(r > limit)),
    }


def _iterations(it: np.ndarray) -> dict:
    """Solver iterations per control step (summed over the step's solves): median, p95, max."""
    if it.size == 0:
        return {"median": None, "p95": None, "max": None}
    return {"median": _f(np.median(it)), "p95": _f(np.percentile(it, 95)), "max": int(it.max())}


def build_summary(result: RunResult, sim: Simulation, scenario_dict: dict, wall_setup: float = 0.0) -> dict:
    """The summary of a finished (or stopped) run. `result` is a loop.RunResult."""
    sc = result.scenario
    # each column is read where it is reduced (helpers below), so the large ones (commands,
    # rates, status: about 130 MB for an hour at 100 Hz) are not held at once
    tr = result.trace.rows
    a = lambda k: np.asarray(tr.get(k, []), dtype=float)  # noqa: E731
    active = np.asarray(tr.get("active", []), dtype=bool)
    # the validation first, before this function's own columns are read: its peak and theirs do not add
    checks = validate_trace(tr, judged=tuple(sc.controller.pieces)) if len(active) else []  # reads its columns only
    limit = float(sc.controller.rate_limit)
    relaxed = np.asarray(tr.get("relaxed", []), dtype=bool)
    tp, trot = a("track_err_pos"), a("track_err_rot")
    weld_p, weld_r = a("weld_err_pos"), a("weld_err_rot")
    torn = bool(len(weld_p) and (weld_p.max() > sc.plant.weld_tear_pos or weld_r.max() > sc.plant.weld_tear_rot))
    ctl = a("control_time")[active] if len(active) else np.zeros(0)
    index = sc.controller.index
    m_key = "mw" if index == "mw" else "ms"
    kinematic = result.params.get("kind") == "kinematic"
    summary = {
        "summary_version": SUMMARY_VERSION,
        "scenario": sc.name,
        "controller": sc.controller.method,
        "index": index,
        **_outcome(result, torn, checks),
        "parameters": scenario_dict,
        "plant": _plant(result, sim, tr, kinematic),
        "versions": package_versions(),
        "steps": result.steps,
        "sim_time": _f(result.sim_time),
        "manipulability": {"index": m_key, **_stats(a(m_key)), "mw": _stats(a("mw")), "ms": _stats(a("ms"))},
        "tracking": {
            "position_m": _err(tp),
            "orientation_rad": _err(trot),
            "position_on_relaxed_steps_m": _err(tp[relaxed]) if relaxed.any() else {"max": None, "rms": None},
            "position_on_solved_steps_m": _err(tp[~relaxed]) if len(tp) else {"max": None, "rms": None},
        },
        "joint_rates": _joint_rates(tr, active, sim.chain.n, limit),
        "solver": _solver(tr, active, limit),
        "welds": {
            **({"meaning": CLOSURE_MEANING} if kinematic else {}),
            "max_position_m": _f(weld_p.max()) if len(weld_p) else None,
            "max_rotation_rad": _f(weld_r.max()) if len(weld_r) else None,
            "tear_bound_m": sc.plant.weld_tear_pos,
            "tear_bound_rad": sc.plant.weld_tear_rot,
            "torn": torn,
        },
        "momentum": {
            **_momentum_peaks(tr if len(active) else {}),
            "L_about": "system centre of mass",
            **({"zero_by_construction": True, "source": KINEMATIC_MOMENTUM} if kinematic else {}),
        },
        **_limits(sim, tr, a),
        "validation": {
            "passed": checks_passed(checks),
            "checks": [c.to_dict() for c in checks],
        },
        "timing": _timing(result, wall_setup, ctl),
    }
    return summary


def _joint_rates(tr, active: np.ndarray, n: int, limit: float) -> dict:
    """Largest commanded and actual joint rates [rad/s], and the steps beyond the limit. The
    commands, then the rates (40 MB each for an hour at 100 Hz), are reduced in row blocks,
    so no full-size temporary is made."""
    out: dict = {"limit": limit, "max_commanded": None, "max_actual": None}
    for key, only_active, beyond, name in (
        ("command", True, lambda x: beyond_limit(x, limit), "commanded"),
        ("thetadot", False, lambda x: np.abs(x) > limit * (1 + ACTUAL_MARGIN), "actual"),
    ):
        peaks, count, i = [], 0, 0  # block maxima: np.max of them keeps a NaN, as np.max of the whole would
        for blk in row_blocks(tr, [key]) if len(active) else ():
            b = np.asarray(blk[key], dtype=float).reshape(-1, n)
            if only_active:
                b = b[active[i : i + len(b)]]
            i += len(blk[key])
            if len(b):
                peaks.append(np.abs(b).max())
                count += int(beyond(b).any(axis=1).sum())
        out[f"max_{name}"] = _f(np.max(peaks)) if peaks else None
        out[f"{name}_limit_violations"] = count
    return out


def _solver(tr, active: np.ndarray, limit: float) -> dict:
    """Solver status counts, relaxed, fallback and damped steps, solves and iterations, the equality
    miss, sigma_min, feasibility."""
    a = lambda k: np.asarray(tr.get(k, []), dtype=float)  # noqa: E731
    counts: dict[str, int] = {}  # the status column is 46 MB for an hour: counted in blocks
    for b in row_blocks(tr, ["status"]) if "status" in tr else ():
        for s, c in zip(*np.unique(np.asarray(b["status"], dtype=str), return_counts=True)):
            counts[str(s)] = counts.get(str(s), 0) + int(c)
    return {
        "status_counts": dict(sorted(counts.items())),
        "relaxed_steps": int(np.asarray(tr.get("relaxed", []), dtype=bool).sum()),
        "fallback_steps": counts.get("fallback", 0),
        "solves": int(a("solves").sum()),
        "capped_solves": int(a("capped").sum()),
        "failed_solves": int(a("failed").sum()),
        "iterations_per_step": _iterations(a("iterations")[active]),
        "max_equality_miss": _f(a("equality_miss").max()) if len(active) else None,
        "min_sigma": _f(a("sigma_min").min()) if len(active) else None,
        "damped_steps": int((a("damping") > 0).sum()),
        "feasibility": _feasibility(a("min_max_rate"), limit),
    }


def _block_peaks(tr, key: str, width: int, figure) -> list:
    """figure(block) (a per-row array) reduced to its maximum in each block of rows of `key`,
    reshaped to (rows, width): the blocks' maxima, whose np.max is the whole column's."""
    out = []
    for b in row_blocks(tr, [key]) if key in tr else ():
        x = figure(np.asarray(b[key], dtype=float).reshape(-1, width))
        if len(x):
            out.append(x.max())
    return out


def _momentum_peaks(tr) -> dict:
    """Largest |P| [kg m/s] and |L| [N m s] of the plant over the run (its momentum_plant rows)."""
    P = _block_peaks(tr, "momentum_plant", 6, lambda h: np.linalg.norm(h[:, :3], axis=1))
    L = _block_peaks(tr, "momentum_plant", 6, lambda h: np.linalg.norm(h[:, 3:], axis=1))
    return {"max_abs_P": _f(np.max(P)) if P else None, "max_abs_L": _f(np.max(L)) if L else None}


def _limits(sim: Simulation, tr, a) -> dict:
    """Issue 15's figures: the base's rotation, the geometry pairs' clearance, the joint-range margins."""
    return {
        "base_attitude": _base_attitude(a("base_rotation"), tr),
        "clearance": _clearance(sim),
        "joint_ranges": _joint_ranges(sim, tr),
    }


def _base_attitude(rotation: np.ndarray, tr) -> dict:
    """The base's rotation since the start [rad] (largest, final) and its largest angular rate [rad/s]
    (from the base_twist rows)."""
    rate = _block_peaks(tr, "base_twist", 6, lambda bt: np.linalg.norm(bt[:, 3:], axis=1))
    return {
        "rotation_max_rad": _f(rotation.max()) if len(rotation) else None,
        "rotation_final_rad": _f(rotation[-1]) if len(rotation) else None,
        "rate_max_rad_s": _f(np.max(rate)) if rate else None,
    }


def _clearance(sim: Simulation) -> dict:
    """Each checked geometry pair's smallest distance over the run [m] (up to CLEARANCE_RANGE), the
    smallest of all and its pair, and the pairs not checked (touching at the start)."""
    pairs = [p.name for p in sim.task.clearance.pairs] if sim.task.clearance is not None else []
    low = getattr(sim, "clearance_low", None)
    low = low if low is not None and len(low) == len(pairs) else np.zeros(0)
    i = int(np.argmin(low)) if low.size else -1
    return {
        "range_m": CLEARANCE_RANGE,
        "min_m": _f(low[i]) if i >= 0 else None,
        "min_pair": pairs[i] if i >= 0 else None,
        "pairs_min_m": {p: _f(v) for p, v in zip(pairs, low)},
        "left_out": list(sim.pairs_left_out),
    }


def _joint_ranges(sim: Simulation, tr) -> dict:
    """The smallest distance of any joint to the nearer end of its range over the run [rad]
    (negative: outside it), which joint, and the ranges (from the theta rows, a block at a time)."""
    lo, hi = sim.task.joint_range
    lows = [
        range_margin(np.asarray(b["theta"], dtype=float).reshape(-1, sim.chain.n), lo, hi).min(axis=0)
        for b in (row_blocks(tr, ["theta"]) if "theta" in tr else ())
        if len(b["theta"])
    ]
    per_joint = np.min(lows, axis=0) if lows else np.full(len(lo), np.nan)
    j = int(np.argmin(per_joint)) if lows else -1
    names = sim.robot.joint_names()
    return {
        "min_margin_rad": _f(per_joint[j]) if j >= 0 else None,
        "joint": names[j] if j >= 0 else None,
        "lower_rad": [_f(x) for x in lo],
        "upper_rad": [_f(x) for x in hi],
    }


def _plant(result, sim, tr, kinematic: bool) -> dict:
    """The plant's parameters; a kinematic plant's also its summed and largest step-doubling error."""
    plant = {**result.params, "model_hash": sim.plant.model_hash, "model_path": str(sim.plant.model_path)}
    if kinematic and "integration_error" in tr:
        err = np.asarray(tr["integration_error"], dtype=float)
        plant["integration_error_rad"] = {"sum": _f(err.sum()), "max": _f(err.max())}
    return plant


def _outcome(result, torn: bool, checks: list) -> dict:
    """ended, the verdict (PASS only if completed, welds held, no fault and every validation check
    passed) with every reason it failed, and stopped_at of a run."""
    word, failed = verdict(result.ended, torn, result.fault.cause if result.fault else None, checks)
    return {
        "ended": result.ended,
        "verdict": word,
        "failed": failed,
        "stopped_at": None
        if result.ended == "completed"
        else {
            "step": result.fault.step if result.fault else result.steps - 1,
            "time": result.fault.time if result.fault else result.sim_time,
            "cause": result.fault.cause if result.fault else "interrupted (Ctrl-C or SIGTERM)",
        },
    }


def _timing(result, wall_setup: float, ctl: np.ndarray) -> dict:
    return {
        "wall_time_s": _f(result.wall_time),
        "setup_time_s": _f(wall_setup),
        "real_time_factor": _f(result.sim_time / result.wall_time) if result.wall_time > 0 else None,
        "control_step_median_us": _f(np.median(ctl) * 1e6) if len(ctl) else None,
        "control_step_p95_us": _f(np.percentile(ctl, 95) * 1e6) if len(ctl) else None,
    }
