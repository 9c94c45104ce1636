"""A sweep file: a base scenario, axes over its dotted fields, and how the axes combine.

    base = "circle"                  # a packaged scenario name, or a scenario file (relative to this file)
    mode = "grid"                    # grid: every combination | zip: the i-th value of every axis together
    repeats = 1                      # each point run this many times (the plant is deterministic:
                                     # repeats differ only in timing)
    [set]                            # optional: fixed overrides applied to every point
    "trajectory.duration" = 2.0
    [axes]                           # keys: the dotted fields that `mjspace run --set` takes
    "controller.method" = ["qp", "pi"]                               # a list
    "controller.alpha" = { range = [0.0, 50.0], num = 3 }            # inclusive; or step = 10.0
    "model.grasp_branch" = { choice = [0, 1], draws = 2, seed = 7 }  # random draws
    "trajectory.center" = { uniform = [[1.6, -0.1, 0], [1.8, 0.1, 0]], draws = 4, seed = 1 }
    "controller.feedback_gain" = { normal = [40.0, 5.0], draws = 4, seed = 2 }
    [report]                         # optional: defaults of `mjspace sweep report`
    figures = ["tracking.position_m.max"]
    thresholds = { "tracking.position_m.max" = ["<=", 0.01] }

Random axes draw with numpy's PCG64 from their own seed, so a file always gives the same
points. Vector fields take vector bounds (element-wise draws). An axis table may carry
`group = "NAME"`: in grid mode, axes of one group are zipped together (equal lengths) and
the groups are crossed with the other axes; this is how one random grasp spans several
fields. Every point's scenario is built and validated before anything runs: a bad axis is a
:class:`~mjspace.errors.ConfigError` naming the field (exit 2).
"""

from __future__ import annotations

import difflib
import itertools
import math
import numbers
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import ConfigError
from ..scenario.settings import Scenario
from ..scenario.toml_io import load_scenario, scenario_names, with_overrides

__all__ = ["SweepSpec", "SweepPoint", "load_sweep", "sweep_from_dict", "sweep_names", "SWEEP_DIR", "MAX_POINTS"]

SWEEP_DIR = Path(__file__).resolve().parent / "packaged"  # the packaged sweep files

MAX_POINTS = 1_000_000  # a grid beyond this is almost surely a typo
_TOP_KEYS = ("name", "description", "base", "mode", "repeats", "set", "axes", "report")
_RANDOM = ("uniform", "normal", "choice")
_AXIS_KINDS = ("values", "range", *_RANDOM)
_AXIS_KEYS = {
    "values": ("values", "group"),
    "range": ("range", "num", "step", "group"),
    "uniform": ("uniform", "draws", "seed", "group"),
    "normal": ("normal", "draws", "seed", "group"),
    "choice": ("choice", "draws", "seed", "group"),
}


@dataclass(frozen=True)
class SweepPoint:
    """One run of a sweep: its place in the file, its axis values and its validated scenario."""

    index: int  # position in the expanded sweep (file order, repeats innermost)
    repeat: int  # 0 .. repeats-1
    values: dict[str, Any]  # axis key -> value (vectors as lists)
    scenario: Scenario


@dataclass
class SweepSpec:
    name: str
    description: str
    base: str  # as written in the file
    mode: str
    repeats: int
    fixed: dict[str, Any]
    axes: dict[str, list[Any]]  # axis key -> expanded values, in file order
    groups: dict[str, str | None]  # axis key -> group name (None: its own axis)
    points: list[SweepPoint] = field(default_factory=list)
    figures: list[str] = field(default_factory=list)
    thresholds: dict[str, tuple[str, float]] = field(default_factory=dict)
    source: str = "<dict>"


def _given(v: Any) -> str:
    text = repr(v)
    return f"{type(v).__name__} {text[:60] + '...' if len(text) > 60 else text}"


def _suggest(word: str, options) -> str:
    close = difflib.get_close_matches(word, list(options), n=1, cutoff=0.6)
    return f"; did you mean {close[0]!r}?" if close else ""


def _int(v: Any, where: str, lo: int = 1) -> int:
    if isinstance(v, bool) or not isinstance(v, int) or v < lo:
        raise ConfigError(where, f"expected a whole number >= {lo}, got {_given(v)}", f"an integer >= {lo}")
    return int(v)


def _number(v: Any, where: str) -> float:
    if isinstance(v, bool) or not isinstance(v, numbers.Real) or not math.isfinite(float(v)):
        raise ConfigError(where, f"expected a finite number, got {_given(v)}", "a finite number")
    return float(v)


def _bound(v: Any, where: str) -> np.ndarray:
    """A scalar or a vector of finite numbers (vector fields draw element-wise)."""
    if isinstance(v, (list, tuple)):
        if not v:
            raise ConfigError(where, "an empty list is not a bound", "a number, or one number per element")
        return np.array([_number(x, where) for x in v])
    return np.array(_number(v, where))


def _plain(x: Any) -> Any:
    """numpy scalars/arrays to plain Python (TOML- and Parquet-friendly)."""
    if isinstance(x, np.ndarray):
        return [float(e) for e in x.ravel()] if x.ndim else float(x)
    if isinstance(x, np.generic):
        return x.item()
    return x


def _expand_axis(key: str, raw: Any) -> tuple[list[Any], str | None]:
    where = f"axes.{key}"
    if isinstance(raw, list):
        if not raw:
            raise ConfigError(where, "an empty list of values", "at least one value")
        return list(raw), None
    if not isinstance(raw, dict):
        raise ConfigError(
            where,
            f"expected a list of values or a table, got {_given(raw)}",
            "a list, or a table with one of " + ", ".join(_AXIS_KINDS),
        )
    kinds = [k for k in _AXIS_KINDS if k in raw]
    if len(kinds) != 1:
        raise ConfigError(
            where,
            f"names {'no' if not kinds else ' and '.join(kinds)} kind of axis",
            "exactly one of " + ", ".join(_AXIS_KINDS),
        )
    kind = kinds[0]
    for k in raw:
        if k not in _AXIS_KEYS[kind]:
            raise ConfigError(
                f"{where}.{k}",
                f"unknown key {k!r} for a {kind} axis{_suggest(k, _AXIS_KEYS[kind])}",
                ", ".join(_AXIS_KEYS[kind]),
            )
    group = raw.get("group")
    if group is not None and (not isinstance(group, str) or not group.strip()):
        raise ConfigError(f"{where}.group", f"expected a name, got {_given(group)}", "a non-empty string")
    spec = raw[kind]
    if kind == "values":
        return _expand_axis(key, spec)[0], group
    if kind == "range":
        return _range_values(where, raw, spec), group
    return _random_values(where, kind, raw, spec), group


def _range_values(where: str, raw: dict, spec: Any) -> list[Any]:
    """A range axis: num values with both ends, or low, low + step, ... <= high."""
    if not isinstance(spec, list) or len(spec) != 2:
        raise ConfigError(f"{where}.range", f"expected [low, high], got {_given(spec)}", "two numbers [low, high]")
    lo, hi = (_number(x, f"{where}.range") for x in spec)
    if ("num" in raw) == ("step" in raw):
        raise ConfigError(
            where,
            "a range needs exactly one of num or step",
            "num = N (N values, both ends included) or step = S (low, low + S, ... <= high)",
        )
    vals: np.ndarray
    if "num" in raw:
        vals = np.linspace(lo, hi, _int(raw["num"], f"{where}.num"))
    else:
        step = _number(raw["step"], f"{where}.step")
        if step <= 0 or hi < lo:
            raise ConfigError(
                f"{where}.step", f"step {step!r} cannot go from {lo!r} to {hi!r}", "step > 0 and low <= high"
            )
        n = int(math.floor((hi - lo) / step + 1e-9)) + 1
        if n > MAX_POINTS:
            raise ConfigError(f"{where}.step", f"{n} values", f"at most {MAX_POINTS}")
        vals = lo + step * np.arange(n)
    ints = (
        all(isinstance(x, int) and not isinstance(x, bool) for x in spec)
        and np.all(vals == np.round(vals))
        and ("step" not in raw or isinstance(raw["step"], int))
    )
    return [int(round(v)) if ints else float(v) for v in vals]


def _random_values(where: str, kind: str, raw: dict, spec: Any) -> list[Any]:
    """Seeded random draws (numpy PCG64): reproducible from the axis's own seed."""
    draws = _int(raw.get("draws"), f"{where}.draws")
    if "seed" not in raw:
        raise ConfigError(
            f"{where}.seed", "a random axis needs a seed (so that the sweep is reproducible)", "seed = an integer >= 0"
        )
    rng = np.random.default_rng(_int(raw["seed"], f"{where}.seed", lo=0))
    if kind == "choice":
        if not isinstance(spec, list) or not spec:
            raise ConfigError(f"{where}.choice", f"expected a non-empty list, got {_given(spec)}", "[a, b, ...]")
        return [spec[int(i)] for i in rng.integers(0, len(spec), size=draws)]
    if not isinstance(spec, list) or len(spec) != 2:
        what = "[low, high]" if kind == "uniform" else "[mean, standard deviation]"
        raise ConfigError(f"{where}.{kind}", f"expected {what}, got {_given(spec)}", what)
    a, b = (_bound(x, f"{where}.{kind}") for x in spec)
    if a.shape != b.shape and a.ndim and b.ndim:
        raise ConfigError(
            f"{where}.{kind}",
            f"bounds of different lengths ({a.size} and {b.size})",
            "two scalars or two vectors of one length",
        )
    shape = (draws,) + np.broadcast_shapes(a.shape, b.shape)
    if kind == "uniform":
        if np.any(b < a):
            raise ConfigError(f"{where}.uniform", f"low {spec[0]!r} > high {spec[1]!r}", "low <= high")
        vals = rng.uniform(a, b, size=shape)
    else:
        if np.any(b < 0):
            raise ConfigError(f"{where}.normal", f"standard deviation {spec[1]!r} < 0", "a standard deviation >= 0")
        vals = rng.normal(a, b, size=shape)
    return [_plain(v) for v in vals]


def _combine(axes: dict[str, list[Any]], groups: dict[str, str | None], mode: str) -> list[dict[str, Any]]:
    """The axis values of every point, in file order (the last axis varies fastest)."""
    if not axes:
        return [{}]
    units: list[list[str]] = []  # each unit: keys that move together
    if mode == "zip":
        units = [list(axes)]
    else:
        seen: dict[str, list[str]] = {}
        for k in axes:
            g = groups[k]
            if g is None:
                units.append([k])
            elif g in seen:
                seen[g].append(k)
            else:
                seen[g] = [k]
                units.append(seen[g])
    for unit in units:
        lengths = {k: len(axes[k]) for k in unit}
        if len(set(lengths.values())) > 1:
            what = "zip mode" if mode == "zip" else f"group {groups[unit[0]]!r}"
            raise ConfigError(
                "axes",
                f"{what} needs axes of equal length, got " + ", ".join(f"{k}: {n}" for k, n in lengths.items()),
                "the same number of values (or draws) on every zipped axis",
            )
    total = math.prod(len(axes[u[0]]) for u in units)
    if total > MAX_POINTS:
        raise ConfigError("axes", f"{total} points", f"at most {MAX_POINTS} (split the sweep)")
    out = []
    for combo in itertools.product(*(range(len(axes[u[0]])) for u in units)):
        out.append({k: axes[k][i] for u, i in zip(units, combo) for k in u})
    return out


def _base(base: Any, source_dir: Path | None) -> Scenario:
    if not isinstance(base, str) or not base.strip():
        raise ConfigError(
            "base",
            f"expected a scenario name or file, got {_given(base)}",
            ", ".join(scenario_names()) + ", or a .toml file",
        )
    path = Path(base)
    if base.lower().endswith(".toml") and source_dir is not None and not path.is_absolute():
        path = source_dir / path
    try:
        return load_scenario(str(path) if base.lower().endswith(".toml") else base)
    except ConfigError as exc:
        raise ConfigError("base", exc.problem, exc.valid) from None


def _overrides(sc: Scenario, over: dict[str, Any], where: str) -> Scenario:
    try:
        return with_overrides(sc, **over)
    except ConfigError as exc:
        raise ConfigError(f"{where} {exc.field}", exc.problem.replace(" (in overrides)", ""), exc.valid) from None


def sweep_from_dict(d: dict, source: str = "<dict>", source_dir: Path | None = None) -> SweepSpec:
    """Validate a sweep dict (the TOML's shape), expand its axes and build every point's scenario."""
    if not isinstance(d, dict):
        raise ConfigError("sweep", f"expected a table, got {_given(d)}", ", ".join(_TOP_KEYS))
    for k in d:
        if k not in _TOP_KEYS:
            raise ConfigError(k, f"unknown key {k!r} in the sweep file{_suggest(k, _TOP_KEYS)}", ", ".join(_TOP_KEYS))
    if "base" not in d:
        raise ConfigError("base", "missing", "base = a packaged scenario name or a scenario file")
    mode = d.get("mode", "grid")
    if mode not in ("grid", "zip"):
        raise ConfigError("mode", f"unknown mode {mode!r}{_suggest(str(mode), ('grid', 'zip'))}", "'grid' or 'zip'")
    repeats = _int(d.get("repeats", 1), "repeats")
    for t in ("set", "axes", "report"):
        if not isinstance(d.get(t, {}), dict):
            raise ConfigError(t, f"expected a table [{t}], got {_given(d[t])}", f"a [{t}] table")
    base = _overrides(_base(d["base"], source_dir), dict(d.get("set", {})), "set:")
    axes: dict[str, list[Any]] = {}
    groups: dict[str, str | None] = {}
    for key, raw in d.get("axes", {}).items():
        axes[key], groups[key] = _expand_axis(key, raw)
        _overrides(base, {key: axes[key][0]}, "axes:")  # an unknown field fails here, before the others expand
    spec = SweepSpec(
        name=str(d.get("name", Path(source).stem if source != "<dict>" else "sweep")),
        description=str(d.get("description", "")),
        base=d["base"],
        mode=mode,
        repeats=repeats,
        fixed=dict(d.get("set", {})),
        axes=axes,
        groups=groups,
        source=source,
    )
    combos = _combine(axes, groups, mode)
    if len(combos) * repeats > MAX_POINTS:
        raise ConfigError("repeats", f"{len(combos) * repeats} points", f"at most {MAX_POINTS}")
    for i, values in enumerate(combos):
        try:
            sc = with_overrides(base, **values)
        except ConfigError as exc:
            raise ConfigError(
                f"axes: {exc.field}",
                f"at point {i} ({_point_text(values)}): " + exc.problem.replace(" (in overrides)", ""),
                exc.valid,
            ) from None
        for r in range(repeats):
            spec.points.append(SweepPoint(index=len(spec.points), repeat=r, values=values, scenario=sc))
    _report_options(spec, d.get("report", {}))
    return spec


def _point_text(values: dict[str, Any]) -> str:
    return ", ".join(f"{k} = {v!r}" for k, v in values.items())


def _report_options(spec: SweepSpec, rep: dict) -> None:
    for k in rep:
        if k not in ("figures", "thresholds"):
            raise ConfigError(
                f"report.{k}", f"unknown key {k!r}{_suggest(k, ('figures', 'thresholds'))}", "figures, thresholds"
            )
    figs = rep.get("figures", [])
    if not isinstance(figs, list) or not all(isinstance(f, str) for f in figs):
        raise ConfigError(
            "report.figures", f"expected a list of column names, got {_given(figs)}", 'e.g. ["tracking.position_m.max"]'
        )
    spec.figures = list(figs)
    th = rep.get("thresholds", {})
    if not isinstance(th, dict):
        raise ConfigError("report.thresholds", f"expected a table, got {_given(th)}", '{ "column" = ["<=", 0.01] }')
    for col, rule in th.items():
        if not (isinstance(rule, list) and len(rule) == 2 and rule[0] in ("<=", ">=", "<", ">")):
            raise ConfigError(
                f"report.thresholds.{col}",
                f"expected [op, value], got {_given(rule)}",
                'op one of "<=", ">=", "<", ">", then a number',
            )
        spec.thresholds[col] = (rule[0], _number(rule[1], f"report.thresholds.{col}"))


def sweep_names() -> list[str]:
    """Names of the packaged sweeps (mjspace/sweep/packaged/*.toml)."""
    return sorted(p.stem for p in SWEEP_DIR.glob("*.toml")) if SWEEP_DIR.is_dir() else []


def load_sweep(path: str | Path) -> SweepSpec:
    """Read and validate a sweep file, or a packaged sweep by name ("grasp_population");
    every failure is a ConfigError naming the field."""
    if isinstance(path, str) and not path.lower().endswith(".toml") and path in sweep_names():
        path = SWEEP_DIR / f"{path}.toml"
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8-sig")
    except FileNotFoundError:
        raise ConfigError(
            "sweep",
            f"file not found: {str(path)!r}",
            "a sweep TOML file, or a packaged sweep: " + ", ".join(sweep_names()),
        ) from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError("sweep", f"cannot read {str(path)!r}: {exc}", "a UTF-8 sweep TOML file") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError("sweep", f"malformed TOML in {str(path)!r}: {exc}", "a sweep TOML file") from None
    return sweep_from_dict(data, source=str(path), source_dir=path.parent)
