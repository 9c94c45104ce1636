"""Load, validate, write and override scenarios (see :mod:`mjspace.scenario`).

Validation is strict: an unknown key, a value of the wrong type, a non-finite number or a
value out of range raises :class:`~mjspace.errors.ConfigError` whose ``field`` is the
dotted TOML path (``"controller.rate_limit"``) and whose message says what was given and
what is valid. Nothing else escapes the public functions for bad *input*: malformed TOML,
unreadable files and junk dicts all end up as ``ConfigError``.

    >>> s = load_scenario("circle")                 # the packaged mjspace/scenarios/circle.toml
    >>> s = load_scenario("runs/my_case.toml")      # any file
    >>> s2 = with_overrides(s, **{"trajectory.duration": 2.0, "controller.method": "pi"})
    >>> text = scenario_to_toml(s2)                 # load_scenario of this text gives s2 back

Rules beyond the per-field ranges:

* an int is accepted where a float is expected (and stored as float); a bool never is;
* vectors (``position``, ``center``, ``start``) are 3 finite numbers, stored as a tuple;
* ``plant.integrator`` and ``plant.timestep`` may be absent (``None``: the MJCF's value);
* when ``plant.timestep`` is given, ``controller.control_period`` must be a whole
  multiple (>= 1) of it, as the field comment in :mod:`mjspace.scenario` requires.
"""

from __future__ import annotations

import dataclasses
import difflib
import math
import numbers
import os
import re
import reprlib
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import ConfigError
from .settings import (
    ControllerSettings,
    ModelSettings,
    PlantOverrides,
    RobotSettings,
    Scenario,
    TargetSettings,
    Trajectory,
)

__all__ = [
    "SCENARIO_DIR",
    "scenario_names",
    "load_scenario",
    "scenario_from_dict",
    "scenario_to_dict",
    "scenario_to_toml",
    "with_overrides",
]

SCENARIO_DIR: Path = Path(__file__).resolve().parent / "packaged"

INTEGRATORS = ("Euler", "RK4", "implicit", "implicitfast")  # MuJoCo's names, case-sensitive


# --------------------------------------------------------------------------------------
# schema
# --------------------------------------------------------------------------------------


@dataclass(frozen=True)
class _Spec:
    """How one field is typed and bounded.

    ``kind``: float | bool | str | enum | vec3 | names | inertia | grasps | waypoints.
    """

    kind: str
    lo: float | None = None
    lo_open: bool = False
    hi: float | None = None
    hi_open: bool = False
    choices: tuple[str, ...] = ()
    optional: bool = False  # None (absent) allowed
    nonempty: bool = False  # str: must not be blank
    unit: str = ""

    def valid(self, name: str) -> str:
        """Human-readable statement of what is valid, e.g. '0 < duration <= 3600 [s]'."""
        unit = f" [{self.unit}]" if self.unit else ""
        if self.kind == "float":
            if self.lo is None and self.hi is None:
                text = f"any finite number{unit}"
            else:
                if self.hi is None:  # only a lower bound: "alpha >= 0"
                    text = f"{name} {'>' if self.lo_open else '>='} {_num(self.lo)}{unit}, finite"
                else:
                    text = name + f" {'<' if self.hi_open else '<='} {_num(self.hi)}{unit}"
                    if self.lo is not None:
                        text = f"{_num(self.lo)} {'<' if self.lo_open else '<='} " + text
        elif self.kind == "int":
            text = f"a whole number {_num(self.lo)} <= {name} <= {_num(self.hi)}"
        elif self.kind == "bool":
            text = "true or false"
        elif self.kind == "str":
            text = "a non-empty string" if self.nonempty else "a string"
        elif self.kind == "enum":
            text = "one of " + ", ".join(repr(c) for c in self.choices)
        elif self.kind == "vec3":
            text = f"3 finite numbers [x, y, z]{unit}"
        elif self.kind == "inertia":
            text = (
                f"3 principal moments [Ixx, Iyy, Izz] or a symmetric 3x3 [[...], [...], [...]]{unit}, positive "
                "definite and physical (each principal moment <= the sum of the other two)"
            )
        elif self.kind == "waypoints":
            text = (
                "an array of tables [[trajectory.waypoints]] with t [s], pos = [x, y, z] [m] and quat = "
                "[w, x, y, z] (unit): at least 2, the first at t = 0, times increasing, every attitude "
                "within 180 deg of the first"
            )
        elif self.kind == "grasps":
            text = (
                "a table of arm names, each {pos = [x, y, z] [m], quat = [w, x, y, z] unit}: the grasp frame "
                "of that arm's end effector in the target frame"
            )
        elif self.kind == "names":
            text = "a list of distinct names (lower case, digits, _), or [] for the default"
        else:  # pragma: no cover - schema bug
            raise AssertionError(self.kind)
        if self.optional:
            text += "; or leave the key out"
            if self.kind == "enum" or self.kind == "float":
                text += " for the MJCF's value"
        return text


def _f(lo=None, hi=None, *, lo_open=False, hi_open=False, unit="", optional=False) -> _Spec:
    return _Spec("float", lo=lo, lo_open=lo_open, hi=hi, hi_open=hi_open, unit=unit, optional=optional)


def _enum(*choices: str, optional: bool = False) -> _Spec:
    return _Spec("enum", choices=choices, optional=optional)


_BOOL = _Spec("bool")

# Top-level scalars, then one table per dataclass. Order = order written to TOML.
_TOP: dict[str, _Spec] = {
    "name": _Spec("str", nonempty=True),
    "description": _Spec("str"),
}

_TABLES: dict[str, tuple[type, dict[str, _Spec]]] = {
    "trajectory": (
        Trajectory,
        {
            "kind": _enum("hold", "circle", "sine", "transport", "waypoints"),
            "duration": _f(0, 3600, lo_open=True, unit="s"),
            "frame": _enum("inertial", "base"),
            "pose": _enum("full", "position"),
            "position": _Spec("vec3", unit="m"),
            "center": _Spec("vec3", unit="m"),
            "radius": _f(0, unit="m"),
            "start": _Spec("vec3", unit="m"),
            "speed": _f(unit="m/s"),
            "amplitude": _f(0, unit="m"),
            "period": _f(0, lo_open=True, unit="s"),
            "displacement": _Spec("vec3", unit="m"),
            "rotation": _Spec("vec3", unit="rad"),
            "waypoints": _Spec("waypoints"),
        },
    ),
    "controller": (
        ControllerSettings,
        {
            "method": _enum("qp", "pi", "gp"),
            "index": _enum("mw", "ms"),
            "alpha": _f(0),
            "gp_gain": _f(0),
            "normalize_gradient": _BOOL,
            "feedback_gain": _f(0, lo_open=True, unit="1/s"),
            "rate_limit": _f(0, 100, lo_open=True, unit="rad/s"),
            "control_period": _f(0, 1, lo_open=True, unit="s"),
            "gradient": _enum("fast", "reference"),
            "gradient_step": _f(0, 1e-2, lo_open=True, unit="rad"),
            "solver": _enum("osqp", "daqp"),
            "eps": _f(0, 1e-2, lo_open=True),
            "slack_weight": _f(0, lo_open=True),
            "damping_threshold": _f(0),
            "feasibility_lp": _BOOL,
            "pieces": _Spec("names"),  # which names exist is the controller registry's to check
        },
    ),
    "model": (
        ModelSettings,
        {
            "include_target": _BOOL,
            "grasp_branch": _Spec("int", lo=0, hi=20),
        },
    ),
    "robot": (
        RobotSettings,
        {
            "name": _enum("paper", "three_arm", "single_arm"),
            "mjcf": _Spec("str", nonempty=True, optional=True),
        },
    ),
    "target": (
        TargetSettings,
        {
            "mass": _f(0, 1e6, lo_open=True, unit="kg", optional=True),
            "inertia": _Spec("inertia", unit="kg m^2", optional=True),
            "grasp": _Spec("grasps", optional=True),
        },
    ),
    "plant": (
        PlantOverrides,
        {
            "integrator": _enum(*INTEGRATORS, optional=True),
            "timestep": _f(0, 0.1, lo_open=True, unit="s", optional=True),
            "weld_tear_pos": _f(0, lo_open=True, unit="m"),
            "weld_tear_rot": _f(0, lo_open=True, unit="rad"),
            "abort_tracking_error": _f(0, lo_open=True, unit="m"),
            "abort_index_ratio": _f(0, 1),
        },
    ),
}

_TOP_KEYS: tuple[str, ...] = (*_TOP, *_TABLES)
_DOTTED_KEYS: tuple[str, ...] = (*_TOP, *(f"{t}.{k}" for t, (_, specs) in _TABLES.items() for k in specs))

_repr = reprlib.Repr()
_repr.maxstring = 60
_repr.maxother = 60
_repr.maxlevel = 3


def _num(x: float) -> str:
    return repr(int(x)) if float(x).is_integer() and abs(x) < 1e15 else repr(x)


def _given(v: Any) -> str:
    """'str 'abc'', 'bool True', ... : the type and a short repr of a rejected value."""
    try:
        text = _repr.repr(v)
    except Exception:  # a hostile __repr__ must not mask the real error
        text = "<unprintable>"
    return f"{type(v).__name__} {text}"


def _where(source: str) -> str:
    return "" if source == "<dict>" else f" (in {source})"


def _suggest(word: str, options: tuple[str, ...] | list[str]) -> str:
    lower = [o for o in options if o.lower() == word.lower()]
    if lower:
        return f"; did you mean {lower[0]!r}? (names are case-sensitive)"
    close = difflib.get_close_matches(word, list(options), n=1, cutoff=0.6)
    return f"; did you mean {close[0]!r}?" if close else ""


# --------------------------------------------------------------------------------------
# validation
# --------------------------------------------------------------------------------------


def _float(v: Any, field: str, spec: _Spec, source: str, what: str = "a number") -> float:
    name = field.rsplit(".", 1)[-1]
    if isinstance(v, bool) or not isinstance(v, numbers.Real):
        extra = " (true/false is not a number)" if isinstance(v, bool) else ""
        raise ConfigError(field, f"expected {what}, got {_given(v)}{extra}{_where(source)}", spec.valid(name))
    try:
        x = float(v)
    except (OverflowError, ValueError, TypeError):
        x = math.inf
    if not math.isfinite(x):
        raise ConfigError(field, f"{_repr.repr(v)} is not a finite number{_where(source)}", spec.valid(name))
    return x


def _check_value(v: Any, field: str, spec: _Spec, source: str) -> Any:
    name = field.rsplit(".", 1)[-1]
    if v is None and spec.optional:
        return None
    if spec.kind == "float":
        x = _float(v, field, spec, source)
        ok = True
        if spec.lo is not None:
            ok &= x > spec.lo if spec.lo_open else x >= spec.lo
        if spec.hi is not None:
            ok &= x < spec.hi if spec.hi_open else x <= spec.hi
        if not ok:
            raise ConfigError(field, f"{x!r} is out of range{_where(source)}", spec.valid(name))
        return x
    if spec.kind == "int":
        if isinstance(v, bool) or not isinstance(v, int):
            raise ConfigError(field, f"expected a whole number, got {_given(v)}{_where(source)}", spec.valid(name))
        if not spec.lo <= v <= spec.hi:
            raise ConfigError(field, f"{v!r} is out of range{_where(source)}", spec.valid(name))
        return int(v)
    if spec.kind == "bool":
        if not isinstance(v, bool):
            raise ConfigError(field, f"expected a boolean, got {_given(v)}{_where(source)}", spec.valid(name))
        return v
    if spec.kind in ("str", "enum"):
        if not isinstance(v, str):
            raise ConfigError(field, f"expected a string, got {_given(v)}{_where(source)}", spec.valid(name))
        try:
            v.encode("utf-8")
        except UnicodeEncodeError:
            raise ConfigError(
                field, f"{_repr.repr(v)} is not valid Unicode text (lone surrogate){_where(source)}", spec.valid(name)
            ) from None
        if spec.kind == "str":
            if spec.nonempty and not v.strip():
                raise ConfigError(field, f"must not be empty, got {v!r}{_where(source)}", spec.valid(name))
            return str(v)
        if v not in spec.choices:
            raise ConfigError(
                field, f"unknown value {_repr.repr(v)}{_suggest(v, spec.choices)}{_where(source)}", spec.valid(name)
            )
        return str(v)
    if spec.kind == "inertia":
        return _inertia(v, field, spec, source)
    if spec.kind == "grasps":
        return _grasps(v, field, spec, source)
    if spec.kind == "waypoints":
        return _waypoints(v, field, spec, source)
    if spec.kind == "vec3":
        items: Any = v
        if not isinstance(items, (list, tuple)) and callable(getattr(items, "tolist", None)):
            try:  # numpy arrays
                items = items.tolist()
            except Exception:
                items = v
        if not isinstance(items, (list, tuple)):
            raise ConfigError(field, f"expected 3 numbers [x, y, z], got {_given(v)}{_where(source)}", spec.valid(name))
        if len(items) != 3:
            raise ConfigError(
                field,
                f"expected 3 numbers [x, y, z], got {len(items)} ({_repr.repr(v)}){_where(source)}",
                spec.valid(name),
            )
        out = []
        for i, item in enumerate(items):
            if isinstance(item, bool) or not isinstance(item, numbers.Real):
                raise ConfigError(
                    field,
                    f"element {i}: expected a number, got {_given(item)}{_where(source)}",
                    spec.valid(name),
                )
            out.append(_float(item, field, spec, source))
        return (out[0], out[1], out[2])
    if spec.kind == "names":
        return _names(v, field, spec, source)
    raise AssertionError(spec.kind)  # pragma: no cover - schema bug


def _numbers(v: Any, n: int, field: str, spec: _Spec, source: str, what: str) -> list[float]:
    if not isinstance(v, (list, tuple)) or len(v) != n:
        raise ConfigError(
            field, f"expected {what}, got {_given(v)}{_where(source)}", spec.valid(field.rsplit(".", 1)[-1])
        )
    return [_float(x, field, spec, source, "a number") for x in v]


def _inertia(v: Any, field: str, spec: _Spec, source: str):
    """3 principal moments or a symmetric 3x3, positive definite and physical; returned as tuples."""
    name = field.rsplit(".", 1)[-1]
    if isinstance(v, (list, tuple)) and len(v) == 3 and all(isinstance(r, (list, tuple)) for r in v):
        rows = [_numbers(r, 3, field, spec, source, "3 numbers per row") for r in v]
        out: tuple = tuple(tuple(r) for r in rows)
        I = rows
        if any(abs(I[i][j] - I[j][i]) > 1e-12 * max(1.0, abs(I[i][j])) for i in range(3) for j in range(3)):
            raise ConfigError(field, f"the 3x3 inertia is not symmetric{_where(source)}", spec.valid(name))
    else:
        d = _numbers(v, 3, field, spec, source, "3 numbers or a 3x3 array")
        out = tuple(d)
        I = [[d[0], 0.0, 0.0], [0.0, d[1], 0.0], [0.0, 0.0, d[2]]]
    ev = np.linalg.eigvalsh(np.array(I))
    if ev[0] <= 0 or ev[2] > ev[0] + ev[1] + 1e-12 * ev[2]:
        raise ConfigError(
            field,
            f"principal moments {np.round(ev, 9).tolist()} are not those of a rigid body{_where(source)}",
            spec.valid(name),
        )
    return out


def _unit_quat(v: Any, field: str, spec: _Spec, source: str) -> tuple:
    q = _numbers(v, 4, field, spec, source, "4 numbers [w, x, y, z]")
    if abs(math.sqrt(sum(c * c for c in q)) - 1.0) > 1e-6:
        raise ConfigError(field, f"{q} is not a unit quaternion{_where(source)}", spec.valid(field.rsplit(".", 1)[-1]))
    return tuple(q)


def _waypoints(v: Any, field: str, spec: _Spec, source: str) -> tuple:
    """((t, pos, quat) as dicts, ...): checked one by one here, as a path in _cross_check."""
    if not isinstance(v, (list, tuple)):
        raise ConfigError(
            field, f"expected an array of tables, got {_given(v)}{_where(source)}", spec.valid("waypoints")
        )
    out = []
    for i, w in enumerate(v):
        f = f"{field}[{i}]"
        if not isinstance(w, Mapping):
            raise ConfigError(
                f, f"expected a table {{t, pos, quat}}, got {_given(w)}{_where(source)}", spec.valid("waypoints")
            )
        _check_keys(w, ("t", "pos", "quat"), f"{f}.", source)
        missing = [k for k in ("t", "pos", "quat") if k not in w]
        if missing:
            raise ConfigError(f, f"missing {', '.join(missing)}{_where(source)}", spec.valid("waypoints"))
        t = _float(w["t"], f"{f}.t", _f(0, unit="s"), source)
        pos = _numbers(w["pos"], 3, f"{f}.pos", spec, source, "3 numbers [x, y, z]")
        out.append({"t": t, "pos": tuple(pos), "quat": _unit_quat(w["quat"], f"{f}.quat", spec, source)})
    return tuple(out)


def _grasps(v: Any, field: str, spec: _Spec, source: str) -> dict:
    """{arm: {"pos": (3,), "quat": (4,) unit}} (arm names are checked against the robot when it is built)."""
    name = field.rsplit(".", 1)[-1]
    if not isinstance(v, Mapping) or not v:
        raise ConfigError(field, f"expected a table of arms, got {_given(v)}{_where(source)}", spec.valid(name))
    out = {}
    for arm, g in v.items():
        f = f"{field}.{arm}"
        if not isinstance(g, Mapping):
            raise ConfigError(f, f"expected a table {{pos, quat}}, got {_given(g)}{_where(source)}", spec.valid(name))
        _check_keys(g, ("pos", "quat"), f"{f}.", source)
        if "pos" not in g or "quat" not in g:
            raise ConfigError(f, f"needs both pos and quat{_where(source)}", spec.valid(name))
        pos = _numbers(g["pos"], 3, f"{f}.pos", spec, source, "3 numbers [x, y, z]")
        out[str(arm)] = {"pos": tuple(pos), "quat": _unit_quat(g["quat"], f"{f}.quat", spec, source)}
    return out


def _names(v: Any, field: str, spec: _Spec, source: str) -> tuple[str, ...]:
    name = field.rsplit(".", 1)[-1]
    if not isinstance(v, (list, tuple)):
        raise ConfigError(field, f"expected a list of names, got {_given(v)}{_where(source)}", spec.valid(name))
    for i, item in enumerate(v):
        if not isinstance(item, str) or not _NAME.fullmatch(item):
            raise ConfigError(field, f"element {i}: {_given(item)} is not a name{_where(source)}", spec.valid(name))
    if len(set(v)) != len(v):
        raise ConfigError(field, f"{_repr.repr(list(v))} names a piece twice{_where(source)}", spec.valid(name))
    return tuple(v)


_NAME = re.compile(r"[a-z][a-z0-9_]*")


def _check_keys(d: Mapping, valid: tuple[str, ...], prefix: str, source: str) -> None:
    where = f"in [{prefix.rstrip('.')}]" if prefix else "at the top level"
    for k in d:
        if not isinstance(k, str):
            raise ConfigError(
                f"{prefix}{_repr.repr(k)}",
                f"keys must be strings, got {_given(k)} {where}{_where(source)}",
                "keys: " + ", ".join(valid),
            )
        if k not in valid:
            raise ConfigError(
                f"{prefix}{k}",
                f"unknown key {k!r} {where}{_suggest(k, valid)}{_where(source)}",
                "keys: " + ", ".join(valid),
            )


def scenario_from_dict(d: dict, source: str = "<dict>") -> Scenario:
    """Validate a TOML-shaped dict and build a :class:`Scenario`; absent keys take the defaults.

    Raises :class:`ConfigError` (and nothing else) for any invalid input; ``source`` (a file
    name, say) is quoted in the messages.
    """
    if not isinstance(d, Mapping):
        raise ConfigError(
            "scenario", f"expected a table of keys, got {_given(d)}{_where(source)}", "keys: " + ", ".join(_TOP_KEYS)
        )
    _check_keys(d, _TOP_KEYS, "", source)
    top = {k: _check_value(d[k], k, spec, source) for k, spec in _TOP.items() if k in d}
    tables: dict[str, Any] = {}
    for tname, (cls, specs) in _TABLES.items():
        t = d.get(tname, {})
        if not isinstance(t, Mapping):
            raise ConfigError(
                tname,
                f"expected a table [{tname}], got {_given(t)}{_where(source)}",
                "a table with keys: " + ", ".join(specs),
            )
        _check_keys(t, tuple(specs), f"{tname}.", source)
        kwargs = {k: _check_value(t[k], f"{tname}.{k}", spec, source) for k, spec in specs.items() if k in t}
        tables[tname] = cls(**kwargs)
    s = Scenario(**top, **tables)
    _cross_check(s, source)
    return s


def _cross_check(s: Scenario, source: str) -> None:
    tr = s.trajectory
    if tr.kind == "waypoints":
        spec = _TABLES["trajectory"][1]["waypoints"]
        wp = tr.waypoints
        times = [w["t"] for w in wp]
        if len(wp) < 2 or times[0] != 0.0 or any(b <= a for a, b in zip(times, times[1:])):
            raise ConfigError(
                "trajectory.waypoints",
                f"times {times}: need at least 2 waypoints, the first at t = 0, times increasing{_where(source)}",
                spec.valid("waypoints"),
            )
        if times[-1] > tr.duration:
            raise ConfigError(
                "trajectory.waypoints",
                f"the last waypoint (t = {times[-1]} s) is after the end of "
                f"the trajectory (duration = {tr.duration} s){_where(source)}",
                spec.valid("waypoints"),
            )
        q0 = wp[0]["quat"]
        for i, w in enumerate(wp):
            dot = abs(sum(a * b for a, b in zip(q0, w["quat"])))
            if 2.0 * math.acos(min(1.0, dot)) > math.pi - 1e-6:
                raise ConfigError(
                    f"trajectory.waypoints[{i}].quat",
                    f"{w['quat']} is 180 deg or more from the first waypoint's attitude{_where(source)}",
                    spec.valid("waypoints"),
                )
    ts = s.plant.timestep
    if ts is not None:
        cp = s.controller.control_period
        ratio = cp / ts  # may overflow to inf for a subnormal timestep
        n = round(ratio) if math.isfinite(ratio) else 0
        if n < 1 or abs(ratio - n) > 1e-9:  # the same test as mjspace.loop applies to the MJCF's timestep
            raise ConfigError(
                "controller.control_period",
                f"{cp!r} s is not a whole multiple of plant.timestep = {ts!r} s{_where(source)}",
                f"k * {ts!r} s for an integer k >= 1 (and <= 1 s)",
            )


# --------------------------------------------------------------------------------------
# loading
# --------------------------------------------------------------------------------------


def scenario_names() -> list[str]:
    """Names of the packaged scenarios (file stems in :data:`SCENARIO_DIR`), sorted."""
    if not SCENARIO_DIR.is_dir():
        return []
    return sorted(p.stem for p in SCENARIO_DIR.glob("*.toml") if p.is_file())


def _valid_names() -> str:
    return ", ".join(repr(n) for n in scenario_names()) + ", or a path to a .toml file"


def load_scenario(name_or_path: str | Path) -> Scenario:
    """Load a packaged scenario by name (``"circle"``) or a TOML file by path.

    A ``str`` ending in ``.toml`` or any ``os.PathLike`` is a path; any other ``str`` is a
    packaged name. Every failure (unknown name, missing or unreadable file, malformed TOML,
    invalid content) raises :class:`ConfigError`.
    """
    if isinstance(name_or_path, os.PathLike):
        path = Path(name_or_path)
    elif isinstance(name_or_path, str):
        if name_or_path.lower().endswith(".toml"):
            path = Path(name_or_path)
        else:
            names = scenario_names()
            if name_or_path not in names:
                raise ConfigError(
                    "scenario", f"unknown scenario {name_or_path!r}{_suggest(name_or_path, names)}", _valid_names()
                )
            path = SCENARIO_DIR / f"{name_or_path}.toml"
    else:
        raise ConfigError("scenario", f"expected a scenario name or a path, got {_given(name_or_path)}", _valid_names())
    return _load_file(path)


def _load_file(path: Path) -> Scenario:
    valid = "a readable UTF-8 TOML file (see mjspace/scenarios/*.toml)"
    try:
        raw = path.read_bytes()
    except FileNotFoundError:
        raise ConfigError("scenario", f"file not found: {str(path)!r}", _valid_names()) from None
    except IsADirectoryError:
        raise ConfigError("scenario", f"{str(path)!r} is a directory, not a file", valid) from None
    except OSError as e:
        raise ConfigError("scenario", f"cannot read {str(path)!r}: {e.strerror or e}", valid) from None
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError as e:
        raise ConfigError("scenario", f"{str(path)!r} is not UTF-8 text: {e}", valid) from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:  # the message carries "(at line L, column C)"
        raise ConfigError("scenario", f"malformed TOML in {str(path)!r}: {e}", valid) from None
    except RecursionError:
        raise ConfigError("scenario", f"malformed TOML in {str(path)!r}: nested too deeply", valid) from None
    return scenario_from_dict(data, source=str(path))


# --------------------------------------------------------------------------------------
# writing
# --------------------------------------------------------------------------------------


def scenario_to_dict(s: Scenario) -> dict:
    """The TOML-shaped dict of ``s``: every field, vectors as lists, ``None`` fields left out.

    ``scenario_from_dict(scenario_to_dict(s)) == s`` for every valid ``s``.
    """
    out: dict[str, Any] = {k: getattr(s, k) for k in _TOP}
    for tname, (_, specs) in _TABLES.items():
        obj = getattr(s, tname)
        t: dict[str, Any] = {}
        for k, spec in specs.items():
            v = getattr(obj, k)
            if v is None:
                continue
            t[k] = _plain(v) if spec.kind in ("vec3", "names", "inertia", "grasps", "waypoints") else v
        out[tname] = t
    return out


def _plain(v: Any) -> Any:
    """Tuples -> lists, recursively (the TOML-shaped form)."""
    if isinstance(v, Mapping):
        return {k: _plain(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_plain(x) for x in v]
    return v


_ESCAPES = {'"': '\\"', "\\": "\\\\", "\b": "\\b", "\t": "\\t", "\n": "\\n", "\f": "\\f", "\r": "\\r"}


def _toml_str(text: str) -> str:
    parts = ['"']
    for ch in text:
        if ch in _ESCAPES:
            parts.append(_ESCAPES[ch])
        elif ord(ch) < 0x20 or ord(ch) == 0x7F:
            parts.append(f"\\u{ord(ch):04X}")
        else:
            parts.append(ch)
    parts.append('"')
    return "".join(parts)


def _toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return _toml_str(v)
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if not math.isfinite(v):  # validated away before we get here
            raise ValueError(f"cannot write non-finite float {v!r}")
        return repr(v)  # shortest repr: round-trips exactly, always valid TOML
    if isinstance(v, (list, tuple)):
        return (
            "[" + ", ".join(_toml_value(x if isinstance(x, (str, list, tuple, Mapping)) else float(x)) for x in v) + "]"
        )
    if isinstance(v, Mapping):  # an inline table
        return "{ " + ", ".join(f"{_toml_key(k)} = {_toml_value(x)}" for k, x in v.items()) + " }"
    raise TypeError(f"cannot write {type(v).__name__} to TOML")  # pragma: no cover - schema bug


def _toml_key(k: str) -> str:
    return k if k and all(c.isalnum() or c in "_-" for c in k) else _toml_str(k)


def scenario_to_toml(s: Scenario) -> str:
    """``s`` as TOML text with every field explicit; ``load_scenario`` of it gives ``s`` back.

    ``s`` is validated first (ConfigError if invalid), so the text always loads.
    """
    s = scenario_from_dict(scenario_to_dict(s), source="<Scenario>")
    d = scenario_to_dict(s)
    lines = ["# mjspace scenario, written by mjspace.scenario.toml_io.scenario_to_toml (all fields explicit)"]
    for k in _TOP:
        lines.append(f"{k} = {_toml_value(d[k])}")
    for tname in _TABLES:
        lines.append("")
        lines.append(f"[{tname}]")
        for k, v in d[tname].items():
            lines.append(f"{k} = {_toml_value(v)}")
    return "\n".join(lines) + "\n"


# --------------------------------------------------------------------------------------
# overrides
# --------------------------------------------------------------------------------------


def with_overrides(s: Scenario, /, **kw: Any) -> Scenario:
    """A validated copy of ``s`` with dotted-key overrides, e.g.
    ``with_overrides(s, **{"trajectory.duration": 2.0, "controller.method": "pi"})``.

    ``None`` for an optional field (``plant.integrator``, ``plant.timestep``) resets it to
    the MJCF's value. Unknown keys and invalid values raise :class:`ConfigError`.
    """
    d = scenario_to_dict(s)
    for key, value in kw.items():
        parts = key.split(".")
        if len(parts) == 1 and key in _TOP:
            d[key] = value
            continue
        if len(parts) == 1 and key in _TABLES:
            raise ConfigError(
                key,
                f"{key!r} is a table; override its fields one by one",
                ", ".join(f"{key}.{k}" for k in _TABLES[key][1]),
            )
        if len(parts) == 2 and parts[0] in _TABLES:
            tname, k = parts
            specs = _TABLES[tname][1]
            if k not in specs:
                raise ConfigError(
                    key,
                    f"unknown key {k!r} in [{tname}]{_suggest(k, tuple(specs))}",
                    ", ".join(f"{tname}.{f}" for f in specs),
                )
            if value is None and specs[k].optional:
                d[tname].pop(k, None)
            else:
                d[tname][k] = value
            continue
        raise ConfigError(key, f"unknown override key {key!r}{_suggest(key, _DOTTED_KEYS)}", ", ".join(_DOTTED_KEYS))
    return scenario_from_dict(d, source="overrides")


def _schema_fields() -> dict[str, set[str]]:
    """Field names per table as the schema knows them (for the schema/dataclass sync test)."""
    return {t: set(specs) for t, (_, specs) in _TABLES.items()}


def _dataclass_fields() -> dict[str, set[str]]:
    return {t: {f.name for f in dataclasses.fields(cls)} for t, (cls, _) in _TABLES.items()}
