"""Load, validate, write and override scenarios (see :mod:`mjspace.scenario.settings`).

Validation is strict: an unknown key, a value of the wrong type, a non-finite number or a
value out of range raises :class:`~mjspace.errors.ConfigError` whose ``field`` is the
dotted TOML path (``"controller.rate_limit"``) and whose message says what was given and
what is valid. Nothing else escapes the public functions for bad *input*: malformed TOML,
unreadable files and junk dicts all end up as ``ConfigError``.

    >>> s = load_scenario("circle")                 # the packaged mjspace/scenario/packaged/circle.toml
    >>> s = load_scenario("runs/my_case.toml")      # any file
    >>> s2 = with_overrides(s, **{"trajectory.duration": 2.0, "controller.method": "pi"})
    >>> text = scenario_to_toml(s2)                 # load_scenario of this text gives s2 back

Rules beyond the per-field ranges:

* an int is accepted where a float is expected (and stored as float); a bool never is;
* vectors (``position``, ``center``, ``start``, ``displacement``, ``rotation``, ``attitude``) are 3 numbers
  within their ranges, stored as a tuple;
* ``plant.integrator``, ``plant.timestep`` and ``plant.servo_time_constant`` may be absent
  (``None``: the MJCF's value; the kinematic plant's step defaults to the control period);
* ``plant.integrator`` and ``plant.servo_time_constant`` belong to the MuJoCo plant: with
  ``plant.kind = "kinematic"`` they must be absent;
* when ``plant.timestep`` is given, ``controller.control_period`` must be a whole
  multiple (>= 1) of it, as the field comment in :mod:`mjspace.scenario` requires.
"""

from __future__ import annotations

import math
import numbers
import os
import re
import tomllib
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from ..errors import ConfigError
from . import obstacle_io
from .checks import SHORT as _repr
from .checks import check_keys as _check_keys
from .checks import given as _given
from .checks import grasps as _grasps
from .checks import inertia as _inertia
from .checks import number as _float
from .checks import sizes as _sizes
from .checks import suggest as _suggest
from .checks import waypoints as _waypoints
from .checks import where as _where
from .schema import DOTTED_KEYS, TABLES, TOP, TOP_KEYS, Spec
from .settings import Scenario, Trajectory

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


def _check_value(v: Any, field: str, spec: Spec, source: str) -> Any:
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
        if spec.lo is None or spec.hi is None or not spec.lo <= v <= spec.hi:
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
    if spec.kind in _COMPOSITE:  # checks.py's checkers of the fields beyond scalars
        return _COMPOSITE[spec.kind](v, field, spec, source)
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
            x = _float(item, field, spec, source)
            if spec.lo is not None and spec.hi is not None and not spec.lo <= x <= spec.hi:
                raise ConfigError(field, f"element {i}: {x!r} is out of range{_where(source)}", spec.valid(name))
            out.append(x)
        return (out[0], out[1], out[2])
    if spec.kind == "names":
        return _names(v, field, spec, source)
    raise AssertionError(spec.kind)  # pragma: no cover - schema bug


def _names(v: Any, field: str, spec: Spec, source: str) -> tuple[str, ...]:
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
_COMPOSITE = {"inertia": _inertia, "grasps": _grasps, "waypoints": _waypoints, "size": _sizes}


def scenario_from_dict(d: dict, source: str = "<dict>") -> Scenario:
    """Validate a TOML-shaped dict and build a :class:`Scenario`; absent keys take the defaults.

    Raises :class:`ConfigError` (and nothing else) for any invalid input; ``source`` (a file
    name, say) is quoted in the messages.
    """
    if not isinstance(d, Mapping):
        raise ConfigError(
            "scenario", f"expected a table of keys, got {_given(d)}{_where(source)}", "keys: " + ", ".join(TOP_KEYS)
        )
    _check_keys(d, TOP_KEYS, "", source)
    top = {k: _check_value(d[k], k, spec, source) for k, spec in TOP.items() if k in d}
    tables: dict[str, Any] = {}
    for tname, (cls, specs) in TABLES.items():
        t = d.get(tname, {})
        if tname == "obstacle" and isinstance(t, (list, tuple)):  # the array of tables [[obstacle]]
            listed = tuple(obstacle_io.entry(e, i, source, _check_value) for i, e in enumerate(t))
            tables[tname] = listed or cls()  # an empty list: no obstacle, as the default table says
            continue
        if not isinstance(t, Mapping):
            raise ConfigError(
                tname,
                f"expected a table [{tname}], got {_given(t)}{_where(source)}",
                "a table with keys: " + ", ".join(specs),
            )
        _check_keys(t, tuple(specs), f"{tname}.", source)
        kwargs = {k: _check_value(t[k], f"{tname}.{k}", spec, source) for k, spec in specs.items() if k in t}
        tables[tname] = cls(**kwargs)
    s = obstacle_io.checked(Scenario(**top, **tables), source)
    _cross_check(s, source)
    return s


def _cross_check(s: Scenario, source: str) -> None:
    angle = math.sqrt(sum(x * x for x in s.trajectory.attitude))
    if angle > math.pi:
        raise ConfigError(
            "trajectory.attitude",
            f"rotation vector {list(s.trajectory.attitude)!r} has angle {angle!r} rad > pi{_where(source)}",
            "a rotation vector [rad] of length <= pi (axis * angle)",
        )
    if s.plant.kind == "kinematic":
        for key in ("integrator", "servo_time_constant"):
            value = getattr(s.plant, key)
            if value is not None:
                raise ConfigError(
                    f"plant.{key}",
                    f"plant.{key} = {value!r} applies to the MuJoCo plant, but plant.kind = 'kinematic'"
                    f"{_where(source)}",
                    f"leave plant.{key} out, or plant.kind = 'mujoco'",
                )
    if s.trajectory.kind == "waypoints":
        if any(s.trajectory.attitude):
            raise ConfigError(
                "trajectory.attitude",
                f"{list(s.trajectory.attitude)!r} with kind = 'waypoints', whose quat fields give the attitude"
                f"{_where(source)}",
                "leave trajectory.attitude out (or [0, 0, 0]) and set each waypoint's quat",
            )
        _check_waypoints(s.trajectory, source)
    ts = s.plant.timestep
    if ts is not None:
        cp = s.controller.control_period
        ratio = cp / ts  # may overflow to inf for a subnormal timestep
        n = round(ratio) if math.isfinite(ratio) else 0
        if n < 1 or abs(ratio - n) > 1e-9:  # the same test as mjspace.sim.loop applies to the MJCF's timestep
            raise ConfigError(
                "controller.control_period",
                f"{cp!r} s is not a whole multiple of plant.timestep = {ts!r} s{_where(source)}",
                f"k * {ts!r} s for an integer k >= 1 (and <= 1 s)",
            )


def _check_waypoints(tr: Trajectory, source: str) -> None:
    spec = TABLES["trajectory"][1]["waypoints"]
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
    out: dict[str, Any] = {k: getattr(s, k) for k in TOP}
    for tname, (_, specs) in TABLES.items():
        obj = getattr(s, tname)
        if isinstance(obj, tuple):  # [[obstacle]]
            out[tname] = [_table_dict(o, specs) for o in obj]
        else:
            out[tname] = _table_dict(obj, specs)
    return out


def _table_dict(obj: Any, specs: dict[str, Spec]) -> dict[str, Any]:
    t: dict[str, Any] = {}
    for k, spec in specs.items():
        v = getattr(obj, k)
        if v is None:
            continue
        t[k] = _plain(v) if spec.kind in ("vec3", "size", "names", "inertia", "grasps", "waypoints") else v
    return t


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
    for k in TOP:
        lines.append(f"{k} = {_toml_value(d[k])}")
    for tname in TABLES:
        for t in d[tname] if isinstance(d[tname], list) else [d[tname]]:
            lines.append("")
            lines.append(f"[[{tname}]]" if isinstance(d[tname], list) else f"[{tname}]")
            for k, v in t.items():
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
        if len(parts) == 1 and key in TOP:
            d[key] = value
            continue
        if obstacle_io.override(d, key, value):  # the whole [obstacle] / [[obstacle]], or obstacle[i].field
            continue
        if len(parts) == 1 and key in TABLES:
            raise ConfigError(
                key,
                f"{key!r} is a table; override its fields one by one",
                ", ".join(f"{key}.{k}" for k in TABLES[key][1]),
            )
        if len(parts) == 2 and parts[0] in TABLES:
            tname, k = parts
            specs = TABLES[tname][1]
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
        raise ConfigError(key, f"unknown override key {key!r}{_suggest(key, DOTTED_KEYS)}", ", ".join(DOTTED_KEYS))
    return scenario_from_dict(d, source="overrides")
