"""What the report needs beyond a run's summary, computed from its trace (report_extra.json):
how far the base twist the controller's own momentum model predicts is from the plant's, the
per-state feasibility of the rate limit (linear program), the index's trend at the end, and the
hash of the code that ran."""

from __future__ import annotations

import numpy as np

from ..control.pieces.rate_limit import beyond_limit
from ..model.feasibility import LP_RTOL
from ..sim.loop import Simulation
from ..sweep.point import code_version

SEARCH_TIMES = (2.0, 5.0, 10.0, 20.0)  # [s] where the 76.76 % search reads m^w/m^w(0) along a run

__all__ = ["SEARCH_TIMES", "min_max_rate", "run_extras"]


def _rel_err(actual: np.ndarray, pred: np.ndarray) -> float | None:
    if len(actual) == 0:
        return None
    peak = float(np.max(np.linalg.norm(actual, axis=1)))
    if peak <= 0 or not np.isfinite(peak):
        return None
    return float(np.max(np.linalg.norm(actual - pred, axis=1)) / peak)


def _trend(t: np.ndarray, m: np.ndarray) -> float | None:
    """Slope of m/m0 over the last 20 % of the run [1/s] (is the index still rising?)."""
    if len(t) < 10 or not m[0]:
        return None
    k = max(int(0.8 * len(t)), 0)
    tt, mm = t[k:], m[k:] / m[0]
    if len(tt) < 2 or tt[-1] <= tt[0]:
        return None
    return float(np.polyfit(tt, mm, 1)[0])


def min_max_rate(sim: Simulation, rows: dict, every: int = 10) -> tuple[np.ndarray, np.ndarray]:
    """Smallest max |thetadot_i| that meets the task equality J thetadot = G^T xdot_t^d + Lambda e
    at every `every`-th recorded state (the QP's Eq. 22b without its slack), by a linear program.

    Above the rate limit the paper's QP has no solution at that state: any controller that
    keeps the limit must miss the task there. Returns (time (K,), rate (K,) [rad/s]; NaN where
    the LP failed).
    """
    from ..model.lie import quat_to_mat

    t_all = np.asarray(rows.get("time", []), float)
    idx = np.arange(0, len(t_all), max(int(every), 1))
    out = np.full(len(idx), np.nan)
    for j, k in enumerate(idx):
        pos, R, twist = sim.reference_at(k * sim.scenario.controller.control_period)
        terms = sim.task.terms(
            np.asarray(rows["base_pos"][k], float),
            quat_to_mat(np.asarray(rows["base_quat"][k])),
            np.asarray(rows["theta"][k], float),
            pos,
            R,
            twist,
            need_gradient=False,
        )
        out[j] = sim.feasibility(terms)
    return t_all[idx], out


def run_extras(sim: Simulation, rows: dict, summary: dict | None) -> dict:
    a = lambda k: np.asarray(rows.get(k, []), dtype=float)  # noqa: E731
    bt = a("base_twist").reshape(-1, 6)
    # Eq. 4 with the controller's own momentum model (without the target where model.include_target
    # is false) at each recorded state: the judge's, every step (sim.judge; `mjspace validate`
    # recomputes it), where the summary's check uses the judge's closed chain, which has the target
    pred_ctrl = a("base_twist_pred_controller").reshape(-1, 6)
    pred_judge = a("base_twist_pred").reshape(-1, 6)
    active = np.asarray(rows.get("active", []), dtype=bool)
    relaxed = np.asarray(rows.get("relaxed", []), dtype=bool)
    cmd = a("command").reshape(-1, sim.chain.n)
    limit = float(sim.scenario.controller.rate_limit)
    n_act = int(active.sum())
    over = beyond_limit(cmd[active], limit).any(axis=1) if n_act else np.zeros(0, bool)
    t = a("time")
    key = "mw" if sim.scenario.controller.index == "mw" else "ms"
    m = a(key)
    try:
        ft, fr = min_max_rate(sim, rows)
    except Exception:  # noqa: BLE001 - a diagnostic, not the run
        ft, fr = np.zeros(0), np.zeros(0)
    good = np.isfinite(fr)
    status = summary.get("solver", {}).get("status_counts", {}) if summary else {}
    return {
        "_pred": pred_ctrl,
        "_feas_t": ft,
        "_feas_rate": fr,
        "min_max_rate_initial": float(fr[0]) if len(fr) and good[0] else None,
        "min_max_rate_max": float(fr[good].max()) if good.any() else None,
        "infeasible_fraction": float((fr[good] > limit * (1 + LP_RTOL)).mean()) if good.any() else None,
        "fallback_steps": int(status.get("fallback", 0)),
        "source_hash": code_version(),
        "controller_model_includes_target": bool(sim.task.momentum.include_target),
        "base_twist_err_controller_model": _rel_err(bt, pred_ctrl),
        "base_twist_err_judge": _rel_err(bt, pred_judge),
        "relaxed_fraction": float(relaxed[active].mean()) if n_act else None,
        "over_limit_fraction": float(over.mean()) if n_act else None,
        "index_trend_end_per_s": _trend(t, m),
        "theta0_norm": float(np.linalg.norm(sim.theta0)),
        # the index m/m(0) at SEARCH_TIMES along the run (the 76.76 % search reads self-motion's)
        "index_at": {
            f"{T:g}": float(m[np.searchsorted(t, T - 1e-9)] / m[0])
            for T in SEARCH_TIMES
            if len(t) and m[0] and t[-1] >= T - 1e-9
        },
    }
