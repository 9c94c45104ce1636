"""The scenario's obstacles as the loader reads them: the array of tables [[obstacle]] entry by entry,
the checks across the list (mjspace.scenario.checks.obstacle per obstacle, distinct names, floating
ones only on the MuJoCo plant), and the overrides of one listed obstacle (``obstacle[i].field``)."""

from __future__ import annotations

import dataclasses
import re
from collections.abc import Callable, Mapping
from typing import Any

from ..errors import ConfigError
from .checks import SHORT, check_keys, given, obstacle_names, suggest, where
from .checks import obstacle as check_obstacle
from .schema import TABLES, Spec
from .settings import ObstacleSettings, Scenario, obstacle_list

__all__ = ["entry", "checked", "override"]


def entry(e: Any, i: int, source: str, check_value: Callable[[Any, str, Spec, str], Any]) -> ObstacleSettings:
    """One table of the [[obstacle]] array: its kind given (not "none"), its fields checked."""
    field, specs = f"obstacle[{i}]", TABLES["obstacle"][1]
    kinds = [k for k in specs["kind"].choices if k != "none"]
    if not isinstance(e, Mapping):
        raise ConfigError(
            field, f"expected a table, got {given(e)}{where(source)}", "a table with keys: " + ", ".join(specs)
        )
    check_keys(e, tuple(specs), f"{field}.", source)
    if "kind" not in e or e["kind"] not in kinds:
        got = "missing" if "kind" not in e else f"unknown value {SHORT.repr(e['kind'])}"
        hint = suggest(e["kind"], kinds) if isinstance(e.get("kind"), str) else ""
        raise ConfigError(
            f"{field}.kind",
            f"{got}{hint}: every [[obstacle]] states its shape{where(source)}",
            "one of " + ", ".join(map(repr, kinds)),
        )
    return ObstacleSettings(
        **{k: check_value(e[k], f"{field}.{k}", spec, source) for k, spec in specs.items() if k in e}
    )


def checked(s: Scenario, source: str) -> Scenario:
    """The scenario with each obstacle checked (checks.obstacle: size count, static at rest, name)
    and its size padded to 3; names distinct; floating ones only on the MuJoCo plant."""
    one = isinstance(s.obstacle, ObstacleSettings)
    obs = (s.obstacle,) if isinstance(s.obstacle, ObstacleSettings) else s.obstacle
    fields = ["obstacle"] if one else [f"obstacle[{i}]" for i in range(len(obs))]
    checked = tuple(check_obstacle(ob, f, source) for ob, f in zip(obs, fields))
    obstacle_names(obstacle_list(checked[0] if one else checked), source)
    if s.plant.kind == "kinematic":
        for ob, f in zip(checked, fields):
            if ob.floating:
                raise ConfigError(
                    f"{f}.floating",
                    f"a floating obstacle needs a free body, and plant.kind = 'kinematic' has none{where(source)}",
                    f"plant.kind = 'mujoco', or {f}.floating = false",
                )
    return dataclasses.replace(s, obstacle=checked[0] if one else checked)


_OBSTACLE_KEY = re.compile(r"obstacle\[(\d+)\]\.(\w+)")


def override(d: dict, key: str, value: Any) -> bool:
    """Apply the override `key` = `value` to the TOML-shaped dict d if it is the obstacles': the whole
    `obstacle` (a table, or an array of tables), or field k of `obstacle[i]`; True if it was. A field
    of the single table (`obstacle.k`) is left to the caller, unless the scenario has a list."""
    indexed = _OBSTACLE_KEY.fullmatch(key)
    parts = key.split(".")
    if len(parts) == 2 and parts[0] == "obstacle" and isinstance(d["obstacle"], list):
        raise ConfigError(
            key,
            f"the scenario has {len(d['obstacle'])} obstacles ([[obstacle]]): say which",
            f"obstacle[i].{parts[1]} for i = 0 .. {len(d['obstacle']) - 1}, or the whole list: "
            "obstacle = [{...}, ...]",
        )
    if key == "obstacle":
        d["obstacle"] = value
        return True
    if indexed is None:
        return False
    obs = d["obstacle"] if isinstance(d["obstacle"], list) else [d["obstacle"]]
    i, k = int(indexed.group(1)), indexed.group(2)
    specs = TABLES["obstacle"][1]
    if i >= len(obs) or (not isinstance(d["obstacle"], list) and obs[0].get("kind") == "none"):
        raise ConfigError(
            key, f"the scenario has {len(obs)} obstacle(s)", f"obstacle[i] for i < {len(obs)}, or the whole list"
        )
    if k not in specs:
        raise ConfigError(key, f"unknown key {k!r} in [[obstacle]]{suggest(k, tuple(specs))}", ", ".join(specs))
    if value is None and specs[k].optional:
        obs[i].pop(k, None)
    else:
        obs[i][k] = value
    return True
