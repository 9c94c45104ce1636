"""The pieces of the scenario checker: short reprs of rejected values, where they came from, and
the value checks beyond scalars (numbers, inertias, unit quaternions, grasp frames, waypoints).
Every failure is a ConfigError naming the dotted field (mjspace.scenario.toml_io uses these)."""

from __future__ import annotations

import dataclasses
import difflib
import math
import numbers as _numbers_abc
import re
import reprlib
from collections.abc import Mapping
from typing import Any

import numpy as np

from ..errors import ConfigError
from .schema import TABLES, VEC_M, Spec, num, real
from .settings import ObstacleSettings

__all__ = [
    "SHORT",
    "given",
    "where",
    "number",
    "numbers",
    "inertia",
    "unit_quat",
    "waypoints",
    "grasps",
    "check_keys",
    "suggest",
    "obstacle",
    "obstacle_names",
    "sizes",
    "SIZES",
]

SHORT = reprlib.Repr()
SHORT.maxstring = 60
SHORT.maxother = 60
SHORT.maxlevel = 3


def given(v: Any) -> str:
    """'str 'abc'', 'bool True', ... : the type and a short repr of a rejected value."""
    try:
        text = SHORT.repr(v)
    except Exception:  # a hostile __repr__ must not mask the real error
        text = "<unprintable>"
    return f"{type(v).__name__} {text}"


def where(source: str) -> str:
    return "" if source == "<dict>" else f" (in {source})"


def number(v: Any, field: str, spec: Spec, source: str, what: str = "a number") -> float:
    name = field.rsplit(".", 1)[-1]
    if isinstance(v, bool) or not isinstance(v, _numbers_abc.Real):
        extra = " (true/false is not a number)" if isinstance(v, bool) else ""
        raise ConfigError(field, f"expected {what}, got {given(v)}{extra}{where(source)}", spec.valid(name))
    try:
        x = float(v)
    except (OverflowError, ValueError, TypeError):
        x = math.inf
    if not math.isfinite(x):
        raise ConfigError(field, f"{SHORT.repr(v)} is not a finite number{where(source)}", spec.valid(name))
    return x


def numbers(v: Any, n: int, field: str, spec: Spec, source: str, what: str) -> list[float]:
    if not isinstance(v, (list, tuple)) or len(v) != n:
        raise ConfigError(
            field, f"expected {what}, got {given(v)}{where(source)}", spec.valid(field.rsplit(".", 1)[-1])
        )
    return [number(x, field, spec, source, "a number") for x in v]


# Ranges of the numbers inside the composite fields (every number has both bounds, as in schema.py)
COORD_RANGE = (float(VEC_M.lo or 0.0), float(VEC_M.hi or 0.0))  # [m] a position coordinate
TIME_RANGE = (0.0, 3600.0)  # [s] a waypoint time (schema: trajectory.duration)
MAX_MOMENT = 1e8  # [kg m^2] a principal moment: 1e6 kg (target.mass's bound) 10 m from its axis


def within(xs: list[float], lo: float, hi: float, field: str, spec: Spec, source: str, unit: str) -> list[float]:
    """xs unchanged if every x is in [lo, hi], else a ConfigError naming the first that is not."""
    for x in xs:
        if not lo <= x <= hi:
            raise ConfigError(
                field,
                f"{x!r} is out of range{where(source)}",
                f"each number {num(lo)} <= x <= {num(hi)} [{unit}]; " + spec.valid(field.rsplit(".", 1)[-1]),
            )
    return xs


def inertia(v: Any, field: str, spec: Spec, source: str) -> tuple:
    """3 principal moments or a symmetric 3x3, positive definite and physical; returned as tuples."""
    name = field.rsplit(".", 1)[-1]
    if isinstance(v, (list, tuple)) and len(v) == 3 and all(isinstance(r, (list, tuple)) for r in v):
        rows = [numbers(r, 3, field, spec, source, "3 numbers per row") for r in v]
        out: tuple = tuple(tuple(r) for r in rows)
        I = rows
        if any(abs(I[i][j] - I[j][i]) > 1e-12 * max(1.0, abs(I[i][j])) for i in range(3) for j in range(3)):
            raise ConfigError(field, f"the 3x3 inertia is not symmetric{where(source)}", spec.valid(name))
    else:
        d = numbers(v, 3, field, spec, source, "3 numbers or a 3x3 array")
        out = tuple(d)
        I = [[d[0], 0.0, 0.0], [0.0, d[1], 0.0], [0.0, 0.0, d[2]]]
    ev = np.linalg.eigvalsh(np.array(I))
    within([float(ev[2])], -math.inf, MAX_MOMENT, field, spec, source, "kg m^2")
    if ev[0] <= 0 or ev[2] > ev[0] + ev[1] + 1e-12 * ev[2]:
        raise ConfigError(
            field,
            f"principal moments {np.round(ev, 9).tolist()} are not those of a rigid body{where(source)}",
            spec.valid(name),
        )
    return out


def unit_quat(v: Any, field: str, spec: Spec, source: str) -> tuple:
    q = numbers(v, 4, field, spec, source, "4 numbers [w, x, y, z]")
    if abs(math.sqrt(sum(c * c for c in q)) - 1.0) > 1e-6:
        raise ConfigError(field, f"{q} is not a unit quaternion{where(source)}", spec.valid(field.rsplit(".", 1)[-1]))
    return tuple(q)


def waypoints(v: Any, field: str, spec: Spec, source: str) -> tuple:
    """((t, pos, quat) as dicts, ...): checked one by one here, as a path in _cross_check."""
    if not isinstance(v, (list, tuple)):
        raise ConfigError(field, f"expected an array of tables, got {given(v)}{where(source)}", spec.valid("waypoints"))
    out = []
    for i, w in enumerate(v):
        f = f"{field}[{i}]"
        if not isinstance(w, Mapping):
            raise ConfigError(
                f, f"expected a table {{t, pos, quat}}, got {given(w)}{where(source)}", spec.valid("waypoints")
            )
        check_keys(w, ("t", "pos", "quat"), f"{f}.", source)
        missing = [k for k in ("t", "pos", "quat") if k not in w]
        if missing:
            raise ConfigError(f, f"missing {', '.join(missing)}{where(source)}", spec.valid("waypoints"))
        t = number(w["t"], f"{f}.t", real(*TIME_RANGE, unit="s"), source)
        within([t], *TIME_RANGE, f"{f}.t", spec, source, "s")
        pos = numbers(w["pos"], 3, f"{f}.pos", spec, source, "3 numbers [x, y, z]")
        within(pos, *COORD_RANGE, f"{f}.pos", spec, source, "m")
        out.append({"t": t, "pos": tuple(pos), "quat": unit_quat(w["quat"], f"{f}.quat", spec, source)})
    return tuple(out)


def grasps(v: Any, field: str, spec: Spec, source: str) -> dict:
    """{arm: {"pos": (3,), "quat": (4,) unit}} (arm names are checked against the robot when it is built)."""
    name = field.rsplit(".", 1)[-1]
    if not isinstance(v, Mapping) or not v:
        raise ConfigError(field, f"expected a table of arms, got {given(v)}{where(source)}", spec.valid(name))
    out = {}
    for arm, g in v.items():
        f = f"{field}.{arm}"
        if not isinstance(g, Mapping):
            raise ConfigError(f, f"expected a table {{pos, quat}}, got {given(g)}{where(source)}", spec.valid(name))
        check_keys(g, ("pos", "quat"), f"{f}.", source)
        if "pos" not in g or "quat" not in g:
            raise ConfigError(f, f"needs both pos and quat{where(source)}", spec.valid(name))
        pos = within(
            numbers(g["pos"], 3, f"{f}.pos", spec, source, "3 numbers [x, y, z]"),
            *COORD_RANGE,
            f"{f}.pos",
            spec,
            source,
            "m",
        )
        out[str(arm)] = {"pos": tuple(pos), "quat": unit_quat(g["quat"], f"{f}.quat", spec, source)}
    return out


def suggest(word: str, options: tuple[str, ...] | list[str]) -> str:
    lower = [o for o in options if o.lower() == word.lower()]
    if lower:
        return f"; did you mean {lower[0]!r}? (names are case-sensitive)"
    close = difflib.get_close_matches(word, list(options), n=1, cutoff=0.6)
    return f"; did you mean {close[0]!r}?" if close else ""


def check_keys(d: Mapping, valid: tuple[str, ...], prefix: str, source: str) -> None:
    place = f"in [{prefix.rstrip('.')}]" if prefix else "at the top level"
    for k in d:
        if not isinstance(k, str):
            raise ConfigError(
                f"{prefix}{SHORT.repr(k)}",
                f"keys must be strings, got {given(k)} {place}{where(source)}",
                "keys: " + ", ".join(valid),
            )
        if k not in valid:
            raise ConfigError(
                f"{prefix}{k}",
                f"unknown key {k!r} {place}{suggest(k, valid)}{where(source)}",
                "keys: " + ", ".join(valid),
            )


def sizes(v: Any, field: str, spec: Spec, source: str) -> tuple[float, ...]:
    """An obstacle's size as given: 1 to 3 numbers within the spec's range (checks.obstacle then
    matches their count to the kind)."""
    name = field.rsplit(".", 1)[-1]
    if not isinstance(v, (list, tuple)) or not 1 <= len(v) <= 3:
        raise ConfigError(field, f"expected 1 to 3 numbers, got {given(v)}{where(source)}", spec.valid(name))
    out = [number(x, field, spec, source) for x in v]
    if not all(float(spec.lo or 0.0) <= x <= float(spec.hi or 0.0) for x in out):
        raise ConfigError(field, f"{out} is out of range{where(source)}", spec.valid(name))
    return tuple(out)


# How many numbers each obstacle kind's size takes, and what they are
SIZES = {
    "sphere": (1, "[radius]"),
    "capsule": (2, "[radius, half-length along z]"),
    "box": (3, "[x, y, z] half extents"),
}
_OBSTACLE_NAME = re.compile(r"[a-z][a-z0-9_]*")


def obstacle(ob: ObstacleSettings, field: str, source: str) -> ObstacleSettings:
    """One obstacle checked beyond its fields' own ranges, its size padded to 3 numbers: the size
    count its kind takes (or 3), each it uses > 0; a name of lower case, digits and _; no initial
    twist on a static obstacle. `field` names it in the messages ("obstacle", "obstacle[1]")."""
    specs = TABLES["obstacle"][1]
    if ob.name is not None and not _OBSTACLE_NAME.fullmatch(ob.name):
        raise ConfigError(
            f"{field}.name",
            f"{ob.name!r} is not a name{where(source)}",
            "lower case letters, digits and _, a letter first",
        )
    size = tuple(ob.size)
    if ob.kind in SIZES:
        k, what = SIZES[ob.kind]
        if len(size) not in (k, 3):
            raise ConfigError(
                f"{field}.size",
                f"a {ob.kind} takes {k} number{'s' if k > 1 else ''} {what}, got {len(size)} ({list(size)})"
                f"{where(source)}",
                specs["size"].valid("size"),
            )
        if min(size[:k]) <= 0.0:
            raise ConfigError(
                f"{field}.size",
                f"{list(size[:k])} m: a {ob.kind}'s {what} must be > 0{where(source)}",
                specs["size"].valid("size"),
            )
    if not ob.floating and (any(ob.velocity) or any(ob.angular_velocity)):
        raise ConfigError(
            f"{field}.velocity",
            f"a static obstacle cannot move (velocity {list(ob.velocity)} m/s, angular_velocity "
            f"{list(ob.angular_velocity)} rad/s){where(source)}",
            f"{field}.floating = true for a drifting obstacle, or zero velocities",
        )
    x, y, z = (*size, 0.0, 0.0, 0.0)[:3]
    return ob if size == (x, y, z) else dataclasses.replace(ob, size=(x, y, z))


def obstacle_names(obstacles: tuple[ObstacleSettings, ...], source: str = "<dict>") -> tuple[str, ...]:
    """Each obstacle's name in the logs (its own, else "obstacle<i>"); ConfigError if two are the same."""
    out = tuple(ob.name if ob.name is not None else f"obstacle{i}" for i, ob in enumerate(obstacles))
    for i, nm in enumerate(out):
        j = out.index(nm)
        if j != i:
            raise ConfigError(
                f"obstacle[{i}].name",
                f"{nm!r} is also obstacle[{j}]'s name{where(source)}",
                'a distinct name per obstacle (an unnamed one is "obstacle<i>", i its place in the list)',
            )
    return out
