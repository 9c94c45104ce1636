"""`mjspace sweep report DIR`: a markdown page and PNG figures from a sweep folder's table.

Every number on the page is computed from results.parquet (and sessions.jsonl for the wall
times): counts of outcomes and verdicts per controller, each figure's median and 10-90 %
range per controller, the fraction of points meeting each threshold of the sweep file's
[report] table, the points that FAIL with their cause, and one PNG per swept field
(that field against each chosen figure, one colour per controller).
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import ConfigError
from ..sim.validation import FAIL, PASS
from .driver import SESSIONS_FILE
from .table import TABLE_FILE, read_table

__all__ = ["write_sweep_report", "DEFAULT_FIGURES", "swept_fields"]

DEFAULT_FIGURES = (
    "tracking.position_m.max",
    "manipulability.ms.min_over_initial",
    "manipulability.ms.final_over_initial",
    "joint_rates.max_actual",
    "solver.relaxed_steps",
)
_GROUP = "controller"
_COLORS = {"qp": "tab:red", "pi": "tab:blue", "gp": "tab:green"}
_OPS = {"<=": np.less_equal, ">=": np.greater_equal, "<": np.less, ">": np.greater}


def _num(x: Any) -> float:
    try:
        v = float(x)
    except (TypeError, ValueError):
        return math.nan
    return v


def _fmt(x: float) -> str:
    if not math.isfinite(x):
        return "n/a"
    return f"{x:.4g}"


def swept_fields(rows: list[dict], axes: list[str]) -> list[str]:
    """The axis columns that vary over the rows (vector fields: each varying element, 'f[i]');
    the controller is the grouping, not a field."""
    out = []
    for a in axes:
        if a == "controller.method":
            continue
        vals: list[Any] = [r.get(a) for r in rows if r.get(a) is not None]
        if vals and isinstance(vals[0], list):
            for i in range(len(vals[0])):
                if len({round(_num(v[i]), 12) for v in vals}) > 1:
                    out.append(f"{a}[{i}]")
        elif len({json.dumps(v) for v in vals}) > 1:
            out.append(a)
    return out


def _value(row: dict, field: str) -> Any:
    if field.endswith("]") and "[" in field:
        name, i = field[:-1].split("[")
        v = row.get(name)
        return v[int(i)] if isinstance(v, list) else None
    return row.get(field)


def _groups(rows: list[dict]) -> list[str]:
    order = ["qp", "pi", "gp"]
    gs = sorted({str(r.get(_GROUP)) for r in rows}, key=lambda g: (order.index(g) if g in order else 9, g))
    return gs


def _stats_table(rows, groups, figures) -> list[str]:
    L = [
        "| figure | " + " | ".join(f"{g}: median [p10, p90] (n)" for g in groups) + " |",
        "| --- |" + " --- |" * len(groups),
    ]
    for f in figures:
        cells = []
        for g in groups:
            v = np.array([_num(r.get(f)) for r in rows if str(r.get(_GROUP)) == g and r.get("outcome") != "error"])
            v = v[np.isfinite(v)]
            cells.append(
                f"{_fmt(np.median(v))} [{_fmt(np.percentile(v, 10))}, {_fmt(np.percentile(v, 90))}] ({len(v)})"
                if len(v)
                else "n/a (0)"
            )
        L.append(f"| `{f}` | " + " | ".join(cells) + " |")
    return L


def _threshold_table(rows, groups, thresholds) -> list[str]:
    if not thresholds:
        return []
    L = ["| rule | " + " | ".join(groups) + " |", "| --- |" + " --- |" * len(groups)]
    for col, (op, val) in thresholds.items():
        cells = []
        for g in groups:
            mine = [r for r in rows if str(r.get(_GROUP)) == g]
            v = np.array([_num(r.get(col)) for r in mine])
            ok = int(np.sum(_OPS[op](v[np.isfinite(v)], val)))
            cells.append(f"{ok}/{len(mine)} ({100.0 * ok / len(mine):.1f} %)" if mine else "n/a")
        L.append(f"| `{col}` {op} {val:g} | " + " | ".join(cells) + " |")
    L.append("")
    L.append("A point that faulted or raised has no figure and counts as not meeting the rule.")
    return L


def _sessions(out: Path) -> list[dict]:
    p = out / SESSIONS_FILE
    if not p.exists():
        return []
    return [json.loads(line) for line in p.read_text().splitlines() if line.strip()]


def _pyplot():
    try:
        import matplotlib
    except ImportError:
        raise ConfigError("sweep report", "matplotlib is not installed", 'pip install -e ".[paper]"') from None
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _plot_field(rows, groups, field: str, figures: list[str], path: Path) -> Path:
    plt = _pyplot()

    n = len(figures)
    cols = min(n, 3)
    nrows = math.ceil(n / cols)
    fig, axs = plt.subplots(nrows, cols, figsize=(4.6 * cols, 3.5 * nrows), squeeze=False)
    xs_all = [_value(r, field) for r in rows]
    nums = [x for x in xs_all if x is not None]
    # a number axis, unless it is a few whole numbers (a grasp branch): those are categories
    numeric = all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in nums) and (
        any(isinstance(x, float) for x in nums) or len(set(nums)) > 6
    )
    cats = sorted({json.dumps(x) for x in nums}, key=lambda c: (len(c), c)) if not numeric else []
    rng = np.random.default_rng(0)  # jitter of categorical points (drawing only)
    for j, f in enumerate(figures):
        ax = axs[j // cols][j % cols]
        allv = []
        for gi, g in enumerate(groups):
            mine = [r for r in rows if str(r.get(_GROUP)) == g]
            y = np.array([_num(r.get(f)) for r in mine])
            x_raw = [_value(r, field) for r in mine]
            if numeric:
                x = np.array([_num(v) for v in x_raw])
            else:
                off = (gi - (len(groups) - 1) / 2) * 0.8 / max(len(groups), 1)
                x = np.array([cats.index(json.dumps(v)) + off if v is not None else np.nan for v in x_raw])
                x = x + rng.uniform(-0.08, 0.08, size=len(x))
            good = np.isfinite(x) & np.isfinite(y)
            allv.extend(y[good].tolist())
            ax.scatter(x[good], y[good], s=12, alpha=0.7, color=_COLORS.get(g), label=f"{g} ({int(good.sum())})")
            if numeric and good.sum() >= 8:  # a running median shows the trend through the scatter
                o = np.argsort(x[good])
                xs, ys = x[good][o], y[good][o]
                k = max(3, len(xs) // 8)
                med = np.array([np.median(ys[max(0, i - k) : i + k + 1]) for i in range(len(xs))])
                ax.plot(xs, med, color=_COLORS.get(g), lw=1.5)
        pos = [v for v in allv if v > 0]
        if pos and len(pos) == len(allv) and max(pos) / min(pos) > 100:
            ax.set_yscale("log")
        if not numeric:
            ax.set_xticks(range(len(cats)), [c.strip('"') for c in cats])
        ax.set_xlabel(field)
        ax.set_ylabel(f, fontsize=8)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    for j in range(n, nrows * cols):
        axs[j // cols][j % cols].axis("off")
    fig.suptitle(f"{field}: each point of the sweep, by controller" + (" (lines: running median)" if numeric else ""))
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path


def _plot_controllers(rows, groups, figures: list[str], path: Path) -> Path:
    """No swept field besides the controller: each figure's distribution per controller."""
    plt = _pyplot()

    n = len(figures)
    fig, axs = plt.subplots(1, n, figsize=(3.6 * n, 3.4), squeeze=False)
    for j, f in enumerate(figures):
        ax = axs[0][j]
        data = []
        for g in groups:
            v = np.array([_num(r.get(f)) for r in rows if str(r.get(_GROUP)) == g])
            data.append(v[np.isfinite(v)])
        ax.boxplot([d if len(d) else [np.nan] for d in data], tick_labels=groups)
        ax.set_title(f, fontsize=8)
        ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path


def _outcomes_table(rows, groups) -> list[str]:
    L = [
        "| controller | points | completed | fault | error | PASS | FAIL |",
        "| --- | --- | --- | --- | --- | --- | --- |",
    ]
    for g in groups:
        mine = [r for r in rows if str(r.get(_GROUP)) == g]
        c = {k: sum(1 for r in mine if r.get("outcome") == k) for k in ("completed", "fault", "error")}
        v = {k: sum(1 for r in mine if r.get("verdict") == k) for k in (PASS, FAIL)}
        L.append(f"| {g} | {len(mine)} | {c['completed']} | {c['fault']} | {c['error']} | {v[PASS]} | {v[FAIL]} |")
    return L


def _not_passed(rows, most: int = 30) -> list[str]:
    bad = [r for r in rows if r.get("verdict") != PASS]
    L = ["", f"## Points that FAIL ({len(bad)})", ""]
    if bad:
        L += ["| point | controller | outcome | cause |", "| --- | --- | --- | --- |"]
        for r in bad[:most]:
            cause = str(r.get("cause") or "").replace("|", "/")[:160]
            L.append(f"| {r.get('point')} | {r.get(_GROUP)} | {r.get('outcome')} | {cause} |")
        if len(bad) > most:
            L.append(f"| ... | | | {len(bad) - most} more in the table |")
    return L


def _sessions_table(sessions: list[dict]) -> list[str]:
    """Each invocation's wall time and runs/min (from the executor's start to its last row)."""
    if not sessions:
        return []
    L = [
        "",
        "## Wall time",
        "",
        "| finished | executor | workers | points run | wall [s] | start-up [s] | runs/min |",
        "| --- | --- | --- | --- | --- | --- | --- |",
    ]
    for s in sessions:
        busy = s["wall_s"] - s.get("start_s", 0.0)
        rate = 60.0 * s["ran"] / busy if s["ran"] and busy > 0 else math.nan
        L.append(
            f"| {s['finished']} | {s['executor']} | {s['workers']} | {s['ran']} | {s['wall_s']:.1f} | "
            f"{s.get('start_s', 0.0):.1f} | {_fmt(rate)} |"
        )
    return L


def write_sweep_report(sweep_dir: str | Path, figures: list[str] | None = None, out: str | Path | None = None) -> Path:
    """Write report.md and figures/*.png for a sweep folder; returns the path of report.md."""
    sweep_dir = Path(sweep_dir)
    if not (sweep_dir / TABLE_FILE).exists() and not (sweep_dir / "parts").is_dir():
        raise ConfigError(
            "sweep report",
            f"{str(sweep_dir)!r} has no {TABLE_FILE}",
            "a folder written by `mjspace sweep FILE --out DIR`",
        )
    out = Path(out) if out is not None else sweep_dir
    meta_path = sweep_dir / "sweep.json"
    meta = json.loads(meta_path.read_text()) if meta_path.exists() else {}
    rows = read_table(sweep_dir).to_pylist()
    cols = set().union(*(r.keys() for r in rows)) if rows else set()
    figures = list(figures or meta.get("figures") or DEFAULT_FIGURES)
    unknown = [f for f in figures if f not in cols]
    if rows and unknown:
        raise ConfigError(
            "--figures",
            f"no column {unknown[0]!r} in the table",
            ", ".join(sorted(c for c in cols if not c.startswith(("timing.", "validation.")))),
        )
    thresholds = {k: (v[0], float(v[1])) for k, v in (meta.get("thresholds") or {}).items()}
    groups = _groups(rows)
    fields = swept_fields(rows, meta.get("axes") or [])
    fig_dir = out / "figures"
    fig_dir.mkdir(parents=True, exist_ok=True)
    pngs = []
    if rows:
        for f in fields:
            safe = f.replace("[", "_").replace("]", "").replace(".", "_")
            pngs.append((f, _plot_field(rows, groups, f, figures, fig_dir / f"{safe}.png")))
        if not fields:
            pngs.append(("controller", _plot_controllers(rows, groups, figures, fig_dir / "by_controller.png")))
    L = [f"# Sweep `{meta.get('name', sweep_dir.name)}`", ""]
    L.append(
        f"{len(rows)} points in the table (the sweep file has {meta.get('points', '?')}; "
        f"mode {meta.get('mode', '?')}, axes: " + ", ".join(f"`{a}`" for a in meta.get("axes", [])) + ")."
    )
    L.append("")
    L += ["## Outcomes", ""] + _outcomes_table(rows, groups)
    L += ["", "## Figures per controller", ""] + _stats_table(rows, groups, figures)
    if thresholds:
        L += ["", "## How often each controller meets the rules", ""] + _threshold_table(rows, groups, thresholds)
    L += _not_passed(rows) + _sessions_table(_sessions(sweep_dir))
    L += ["", "## Figures", ""]
    for f, p in pngs:
        L.append(f"![{f}]({p.relative_to(out).as_posix()})")
        L.append("")
    path = out / "report.md"
    path.write_text("\n".join(L) + "\n")
    return path
