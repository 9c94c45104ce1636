"""The report's figures (Figs. 3-9, the ablation, the predicted base twist), drawn from the run
summaries and traces with matplotlib (Agg). A figure that cannot be drawn says why on its axes."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from .claims import METHODS, PAPER_SELF_MOTION_GAIN, RATE_LIMIT
from .experiments import READINGS, Reading
from .figure_pool import draw_all
from .summaries import alpha_runs, get, run_key, tag, why_not

__all__ = ["FIGURES", "draw_figures"]

METHOD_NAMES = {"pi": "pseudoinverse", "gp": "gradient projection", "qp": "QP (paper)"}

# ======================================================================================


def _plt():
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    return plt


def _save(plt: Any, fig: Any, path: Path) -> Path:
    """Lay out, write `path` as a 110-dpi PNG, close the figure; returns `path`."""
    fig.tight_layout()
    fig.set_layout_engine(None)  # laid out: savefig need not draw it once more for a layout engine
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _legend(ax, **kw):
    if ax.get_legend_handles_labels()[0]:
        ax.legend(**kw)


def _note_missing(ax, key, s):
    ax.text(
        0.5,
        0.5,
        (why_not(key, s) or f"{key}: no trace").replace(", FAIL", "\nFAIL"),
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
    data = get(sweep, "data") if get(sweep, "ok") else None
    if data is None:
        for ax in (a, b):
            ax.text(
                0.5,
                0.5,
                "Fig. 3 sweep failed:\n" + str(get(sweep, "error", default="not run"))[-300:],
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
    return _save(plt, fig, path)


def fig4(s: Mapping | None, tr: Mapping | None, key: str, path: Path) -> Path:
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
        axs[0].set_title("(a) normalized m^w (paper's Fig. 4b)", fontsize=9)
        bp = tr["base_pos"] - tr["base_pos"][0]
        for i, c in enumerate("xyz"):
            axs[1].plot(t, 1e3 * bp[:, i], label=f"base {c}")
        axs[1].set_ylabel("base displacement [mm]")
        _legend(axs[1], fontsize=7)
        axs[1].set_title("(b) base motion (paper's Fig. 4a)", fontsize=9)
        joint_lines(axs[2], t, tr["theta"])
        axs[2].set_ylabel("joint angles [rad]")
        axs[2].set_title("(c) joint motion (paper's Fig. 4a)", fontsize=9)
        for ax in axs:
            ax.set_xlabel("t [s]")
            _stop_marker(ax, s, tr)
    fig.suptitle("Fig. 4: self-motion, target held at [2.5, 0, 0] m", fontsize=10)
    return _save(plt, fig, path)


def fig5(summaries: Mapping, traces: Mapping, path: Path) -> Path:
    plt = _plt()
    fig, ax = plt.subplots(figsize=(6.5, 4))
    runs = alpha_runs(summaries)
    for a, key in runs:
        tr = traces.get(key)
        if tr is None:
            ax.plot([], [], label=f"alpha {a:g}: {summaries[key].get('ended')} (no trace)")
            continue
        ax.plot(tr["time"], tr["ms"] / tr["ms"][0], label=f"alpha = {a:g}" + tag(summaries[key]))
        _stop_marker(ax, summaries[key], tr)
    ax.set_xlabel("t [s]")
    ax.set_ylabel("m^s / m^s(0)")
    ax.set_title("Fig. 5: circle, QP, different alpha", fontsize=10)
    _legend(ax, fontsize=7)
    return _save(plt, fig, path)


def fig_paths(
    summaries: Mapping, traces: Mapping, scenario: str, title: str, path: Path, reading: str = "baseline"
) -> Path:
    """Figs. 6, 8: (a) target path actual vs desired, (b) the base's path, (c) normalized m^s per method
    (the paper's panels a, a and b)."""
    plt = _plt()
    fig, axs = plt.subplots(1, 3, figsize=(14, 4.2))
    for i, m in enumerate(METHODS):
        key = run_key(reading, scenario, m)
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
        axs[2].plot(tr["time"], tr["ms"] / tr["ms"][0], label=METHOD_NAMES[m] + tag(s))
        _stop_marker(axs[2], s, tr)
    axs[0].set_aspect("equal", adjustable="datalim")
    axs[0].set_xlabel("x [m]")
    axs[0].set_ylabel("y [m]")
    axs[0].set_title("(a) target path (paper's panel a)", fontsize=9)
    axs[1].set_xlabel("base x [mm]")
    axs[1].set_ylabel("base y [mm]")
    axs[1].set_title("(b) base path, magnified (paper's panel a)", fontsize=9)
    axs[2].set_xlabel("t [s]")
    axs[2].set_ylabel("m^s / m^s(0)")
    axs[2].set_title("(c) normalized m^s (paper's panel b)", fontsize=9)
    for ax in axs:
        _legend(ax, fontsize=7)
    fig.suptitle(title, fontsize=10)
    return _save(plt, fig, path)


JOINT_COLOURS = ["#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd", "#8c564b", "#e377c2"]


def joint_lines(ax: Any, t: np.ndarray, Y: np.ndarray, legend: bool = True) -> None:
    """14 joint curves as two labelled groups: joint k of both arms in colour k, left arm solid,
    right arm dashed; the legend names the colours once and the two line styles."""
    from matplotlib.lines import Line2D

    Y = np.asarray(Y)
    n = Y.shape[1]
    half = n // 2 if n % 2 == 0 else n
    for j in range(n):
        colour = JOINT_COLOURS[(j % half) % len(JOINT_COLOURS)]
        ax.plot(t, Y[:, j], color=colour, lw=0.9, ls="-" if j < half else "--")
    if legend:
        handles = [
            Line2D([], [], color=JOINT_COLOURS[k % len(JOINT_COLOURS)], lw=1.5, label=f"joint {k + 1}")
            for k in range(half)
        ]
        if half < n:
            handles += [
                Line2D([], [], color="0.3", ls="-", label="left arm"),
                Line2D([], [], color="0.3", ls="--", label="right arm"),
            ]
        extra, _labels = ax.get_legend_handles_labels()
        ax.legend(handles=handles + extra, fontsize=6, ncol=3, loc="best")


def fig_rates(
    summaries: Mapping, traces: Mapping, scenario: str, title: str, path: Path, reading: str = "baseline"
) -> Path:
    """Figs. 7, 9: commanded joint rates of pi, gp, qp against the 0.5 rad/s limit (joint k of both arms
    in colour k, left arm solid, right arm dashed; the legend on the first panel)."""
    plt = _plt()
    fig, axs = plt.subplots(1, 3, figsize=(14, 3.8), sharey=True)
    for ax, m in zip(axs, METHODS):
        key = run_key(reading, scenario, m)
        tr, s = traces.get(key), summaries.get(key)
        ax.set_title(f"({'abc'[METHODS.index(m)]}) {METHOD_NAMES[m]}", fontsize=9)
        if tr is None:
            _note_missing(ax, key, s)
            continue
        act = np.asarray(tr.get("active", np.ones(len(tr["time"]), bool)), bool)
        ax.set_yscale("symlog", linthresh=1.0)  # linear within +-1 rad/s, logarithmic beyond
        lim = get(s, "joint_rates", "limit", default=RATE_LIMIT)
        for sgn in (1, -1):
            ax.axhline(sgn * lim, color="k", ls=":", lw=1.2, label=f"limit +-{lim:g}" if sgn > 0 else None)
        joint_lines(ax, tr["time"][act], tr["command"][act], legend=ax is axs[0])
        ax.set_xlabel("t [s]")
        _stop_marker(ax, s, tr)
    axs[0].set_ylabel("commanded joint rate [rad/s] (symlog)")
    fig.suptitle(title, fontsize=10)
    return _save(plt, fig, path)


def fig_feasibility(summaries: Mapping, traces: Mapping, path: Path, reading: str = "baseline") -> Path:
    """Smallest max joint rate that meets the task, along each run's own path, against the limit."""
    plt = _plt()
    fig, axs = plt.subplots(1, 2, figsize=(12, 3.8), sharey=True)
    for ax, sc in zip(axs, ("circle", "sine")):
        for m in METHODS:
            key = run_key(reading, sc, m)
            tr = traces.get(key)
            if tr is None or "feas_rate" not in tr or not len(tr["feas_rate"]):
                continue
            ax.plot(tr["feas_time"], tr["feas_rate"], label=f"along {m}'s path" + tag(summaries.get(key)))
        ax.axhline(RATE_LIMIT, color="k", ls="--", lw=1, label="limit 0.5 rad/s")
        ax.set_yscale("log")
        ax.set_xlabel("t [s]")
        ax.set_title(f"{sc}: min over thetadot of max |thetadot_i| s.t. the task equality", fontsize=9)
        _legend(ax, fontsize=7)
    axs[0].set_ylabel("[rad/s]")
    return _save(plt, fig, path)


def fig_ablation(summaries: Mapping, traces: Mapping, path: Path, readings: tuple[Reading, ...] = READINGS) -> Path:
    plt = _plt()
    fig, axs = plt.subplots(1, 3, figsize=(15, 4))
    panels = (("self_motion", "mw", ("qp",)), ("circle", "ms", ("pi", "qp")), ("sine", "ms", ("pi", "qp")))
    for ax, (sc, idx, methods) in zip(axs, panels):
        for j, r in enumerate(readings):
            for m in methods:
                key = run_key(r.name, sc, m)
                tr = traces.get(key)
                if tr is None:
                    continue
                ax.plot(
                    tr["time"],
                    tr[idx] / tr[idx][0],
                    color=f"C{j}",
                    ls="-" if m == "qp" else ":",
                    lw=1.2,
                    label=f"{r.name}, {m}" + tag(summaries.get(key)),
                )
        ax.set_title(f"{sc}: {'m^w' if idx == 'mw' else 'm^s'} / initial (solid qp, dotted pi)", fontsize=9)
        ax.set_xlabel("t [s]")
        _legend(ax, fontsize=6)
    return _save(plt, fig, path)


def fig_base_twist(
    summaries: Mapping, traces: Mapping, extras: Mapping, path: Path, scenario: str = "circle", method: str = "qp"
) -> Path:
    """The base twist of the no-target reading: plant vs the judge's prediction (target in) vs the
    controller's own model (target out), and the baseline's error for comparison."""
    plt = _plt()
    fig, axs = plt.subplots(1, 3, figsize=(15, 4))
    for r, ax in (("no-target", axs[0]), ("baseline", axs[1])):
        key = run_key(r, scenario, method)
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
    return _save(plt, fig, path)


# ======================================================================================
# the report
# ======================================================================================


def fig_settings(summaries: Mapping, traces: Mapping, path: Path) -> Path:
    """m^s/m^s(0) of pi, gp, qp on the circle and the sine: closed loop solid, kinematic plant dashed."""
    plt = _plt()
    fig, axs = plt.subplots(1, 2, figsize=(12, 4.2))
    for ax, sc in zip(axs, ("circle", "sine")):
        for i, m in enumerate(METHODS):
            for reading, style in (("baseline", "-"), ("kinematic", "--")):
                key = run_key(reading, sc, m)
                tr, s = traces.get(key), summaries.get(key)
                if tr is None:
                    _note_missing(ax, key, s)
                    continue
                label = f"{METHOD_NAMES[m]}, {'closed loop' if reading == 'baseline' else 'kinematic'}" + tag(s)
                ax.plot(tr["time"], tr["ms"] / tr["ms"][0], style, color=f"C{i}", lw=1.2, label=label)
                _stop_marker(ax, s, tr)
        ax.set_xlabel("t [s]")
        ax.set_ylabel("m^s / m^s(0)")
        ax.set_title(sc, fontsize=9)
        _legend(ax, fontsize=7)
    return _save(plt, fig, path)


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
    "settings": ("settings_ms.png", "Closed loop (solid) and kinematic plant (dashed): normalized m^s"),
}


def draw_figures(
    fig_dir: Path,
    summaries: Mapping,
    traces: Mapping,
    extras: Mapping,
    sweep: Mapping | None,
    readings: tuple[Reading, ...] = READINGS,
    processes: int = 1,
) -> tuple[dict, dict]:
    """Every figure into fig_dir: ({name: path}, {name: why it could not be drawn}).
    processes: 2 draws them in two processes where it can (mjspace.paper.figure_pool)."""
    fig_dir.mkdir(parents=True, exist_ok=True)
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
        "settings": lambda p: fig_settings(summaries, traces, p),
    }
    _plt()  # matplotlib imported and on Agg before any fork: a child starts from this state
    return draw_all(jobs, {name: fig_dir / FIGURES[name][0] for name in jobs}, processes)
