"""``mjspace plot RUN_DIR``: one PNG of a run from its timeseries.npz.

Panels, lettered in reading order: (a) the target's path against the reference (top view,
x-y plane of the inertial frame), (b) tracking error (position [mm], rotation [mrad]), (c) m^w
and m^s divided by their initial values, (d) and (e) each arm's joint rates against the rate
limit (one panel per arm of the run's robot, its arms shared out over the two panels when it has
more; joint k of a panel in colour k; plant rates solid, commands dotted), (f) |P| and |L|
of the plant (log scale: they should sit at round-off). Steps on which the QP relaxed the
task are shaded in every time plot.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from ..errors import ConfigError
from ..recorders.run_folder import FIGURE, SCENARIO, SUMMARY, TIMESERIES

__all__ = ["plot_run"]

_TAB10 = ["#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd", "#8c564b", "#e377c2"]


def _load(run_dir: Path) -> tuple[dict, dict]:
    ts = run_dir / TIMESERIES
    if not ts.is_file():
        raise ConfigError("RUN_DIR", f"{run_dir} has no timeseries.npz", "a run folder written by `mjspace run`")
    rows = dict(np.load(ts))
    sp = run_dir / SUMMARY
    summary = json.loads(sp.read_text()) if sp.is_file() else {}
    return rows, summary


def _arm_panels(run_dir: Path, n: int) -> list[tuple[str, list[int]]]:
    """(title, joint indices) of at most two joint-rate panels: one per arm of the run's robot (its
    scenario.toml's [robot]), the arms shared out over the two panels when there are more; one
    panel of all n joints when the robot cannot be loaded or does not have n joints."""
    from ..errors import MjspaceError
    from ..scenario.toml_io import load_scenario
    from ..sim.factory import scenario_robot

    try:
        robot, _ = scenario_robot(load_scenario(run_dir / SCENARIO))
    except MjspaceError:
        return [("joints", list(range(n)))]
    if robot.n_joints != n:
        return [("joints", list(range(n)))]
    arms = [(a.name, list(range(sl.start, sl.stop))) for a, sl in zip(robot.arms, robot.joint_slices)]
    if len(arms) <= 2:
        return [(f"{name} arm", idx) for name, idx in arms]
    half = (len(arms) + 1) // 2
    return [
        ("arms " + ", ".join(name for name, _ in group), [j for _, idx in group for j in idx])
        for group in (arms[:half], arms[half:])
    ]


def _relaxed_spans(t: np.ndarray, relaxed: np.ndarray) -> list[tuple[float, float]]:
    """[start, end) times of runs of relaxed steps (each step covers until the next sample)."""
    r = np.asarray(relaxed, dtype=bool)
    if not r.any():
        return []
    dt = float(np.median(np.diff(t))) if len(t) > 1 else 0.01
    edges = np.diff(np.concatenate([[0], r.astype(int), [0]]))
    starts, ends = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)
    return [(float(t[a]), float(t[b - 1] + dt)) for a, b in zip(starts, ends)]


def _shade(ax, spans) -> None:
    for k, (a, b) in enumerate(spans):
        ax.axvspan(a, b, color="0.85", lw=0, zorder=0, label="QP relaxed" if k == 0 else None)


def plot_run(run_dir: str | Path, out: str | Path | None = None) -> Path:
    """Write the run's figure (default ``RUN_DIR/run.png``) and return its path."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    run_dir = Path(run_dir)
    rows, summary = _load(run_dir)
    out = run_dir / FIGURE if out is None else Path(out)
    t = rows["time"]
    spans = _relaxed_spans(t, rows.get("relaxed", np.zeros_like(t)))
    limit = summary.get("joint_rates", {}).get("limit")
    n = rows["thetadot"].shape[1]
    cmd = np.where(rows["active"][:, None], rows["command"], np.nan) if "active" in rows else rows["command"]
    arms = _arm_panels(run_dir, n)

    fig = plt.figure(figsize=(13, 10), constrained_layout=True)
    gs = fig.add_gridspec(3, 2)
    axes = [
        fig.add_subplot(gs[0, 0]),
        fig.add_subplot(gs[0, 1]),
        fig.add_subplot(gs[1, 0]),
        fig.add_subplot(gs[1, 1]),
        fig.add_subplot(gs[2, 0]),
        fig.add_subplot(gs[2, 1]),
    ]
    ax_path, ax_err, ax_m, ax_l, ax_r, ax_p = axes
    arm_axes = [ax_l, ax_r][: len(arms)]
    letters = "abcdef"
    order = [ax_path, ax_err, ax_m, ax_l, ax_r, ax_p]  # reading order: row by row

    _path_panel(ax_path, rows)
    _error_panel(ax_err, t, rows, spans)
    _manipulability_panel(ax_m, t, rows, spans)
    for ax, (name, idx) in zip(arm_axes, arms):
        _rates_panel(ax, t, rows["thetadot"], cmd, idx, name, limit, spans)
    _momentum_panel(ax_p, t, rows["momentum_plant"], spans)
    for ax in axes:
        ax.grid(alpha=0.3)
    if len(arms) == 1:
        ax_r.set_visible(False)
    for letter, ax in zip(letters, [a for a in order if a.get_visible()]):
        ax.set_title(f"({letter}) " + ax.get_title(), fontsize=10)
    title = (
        f"{summary.get('scenario', run_dir.name)} / {summary.get('controller', '?')}: "
        f"ended {summary.get('ended', '?')}, verdict {summary.get('verdict', '?')}"
    )
    fig.suptitle(title)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out


def _path_panel(ax, rows: dict) -> None:
    des, act = rows["target_pos_des"], rows["target_pos"]
    ax.plot(des[:, 0], des[:, 1], color="#2ca02c", lw=2.0, label="reference")
    ax.plot(act[:, 0], act[:, 1], color="#d62728", lw=1.2, label="target")
    ax.plot(act[:1, 0], act[:1, 1], "ko", ms=4, label="start")
    ax.set(xlabel="x [m]", ylabel="y [m]", title="target path (inertial frame, top view)")
    ax.set_aspect("equal", adjustable="datalim")
    ax.legend(loc="best", fontsize=8)


def _error_panel(ax, t: np.ndarray, rows: dict, spans) -> None:
    _shade(ax, spans)
    ax.plot(t, 1e3 * rows["track_err_pos"], color="#1f77b4", label="position [mm]")
    if np.isfinite(rows["track_err_rot"]).any():
        ax.plot(t, 1e3 * rows["track_err_rot"], color="#ff7f0e", label="rotation [mrad]")
    ax.set(xlabel="t [s]", ylabel="mm, mrad", title="tracking error")
    ax.legend(loc="upper left", fontsize=8)


def _manipulability_panel(ax, t: np.ndarray, rows: dict, spans) -> None:
    _shade(ax, spans)
    for key, lab, c in (("mw", "m^w", "#9467bd"), ("ms", "m^s", "#8c564b")):
        v = rows[key]
        if np.isfinite(v[0]) and v[0] != 0:
            ax.plot(t, v / v[0], color=c, label=f"{lab} / {lab}(0)  ({lab}(0) = {v[0]:.3g})")
    ax.set(xlabel="t [s]", ylabel="normalised", title="manipulability")
    ax.legend(loc="best", fontsize=8)


def _rates_panel(ax, t: np.ndarray, rates: np.ndarray, cmd: np.ndarray, idx, name: str, limit, spans) -> None:
    """One arm's joint rates (solid) and commands (dotted), joint k in colour k, against the limit."""
    _shade(ax, spans)
    for k, j in enumerate(idx):
        c = _TAB10[k % len(_TAB10)]
        ax.plot(t, rates[:, j], color=c, lw=1.2, label=f"joint {k + 1}")
        ax.plot(t, cmd[:, j], color=c, lw=0.8, ls=":")  # no command after the last step
    if limit is not None:
        ax.axhline(limit, color="k", ls="--", lw=1.0, label=f"limit +-{limit:g}")
        ax.axhline(-limit, color="k", ls="--", lw=1.0)
    ax.set(xlabel="t [s]", ylabel="rad/s", title=f"{name}: joint rates (solid plant, dotted command)")
    ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.16), fontsize=7, ncol=5, frameon=False)


def _momentum_panel(ax, t: np.ndarray, h: np.ndarray, spans) -> None:
    _shade(ax, spans)
    ax.semilogy(t, np.maximum(np.linalg.norm(h[:, :3], axis=1), 1e-300), label="|P| [kg m/s]")
    ax.semilogy(t, np.maximum(np.linalg.norm(h[:, 3:], axis=1), 1e-300), label="|L| [N m s] (about the COM)")
    ax.set(xlabel="t [s]", ylabel="momentum", title="plant momentum (starts at zero)")
    ax.legend(loc="best", fontsize=8)
