"""The paper's future work, measured (issue 15): the report's "Extensions" table.

Runs (group "extensions" of :func:`mjspace.paper.experiments.plan`): each extension scenario
as it ships, with its piece, and again with the QP's own pieces only (``controller.pieces =
[]``: the paper's controller on the same task):

    circle_base_attitude   base_attitude          the base within 0.1 rad and 0.05 rad/s
    circle_clearance       collision_avoidance    every checked geometry pair 0.02 m apart
    circle_drifting_obstacle  collision_avoidance the same, a free-floating sphere drifting through
    circle_obstacles       collision_avoidance    the same, a static box and a drifting sphere
    self_motion_limits     joint_limits           every joint within +-2.5 rad

Every number in the table is read from the runs' summaries.
"""

from __future__ import annotations

from collections.abc import Mapping

from .experiments import RunSpec
from .summaries import fmt, get
from .tables import markdown_table

__all__ = ["EXTENSIONS", "extension_specs", "extensions_table", "extensions_section"]

# scenario -> (the piece it adds, what it keeps)
EXTENSIONS = {
    "circle_base_attitude": ("base_attitude", "base within 0.1 rad, 0.05 rad/s"),
    "circle_clearance": ("collision_avoidance", "pairs >= 0.02 m apart"),
    "circle_drifting_obstacle": ("collision_avoidance", "pairs >= 0.02 m apart, a sphere drifting"),
    "circle_obstacles": ("collision_avoidance", "pairs >= 0.02 m apart, a static box and a drifting sphere"),
    "self_motion_limits": ("joint_limits", "joints within +-2.5 rad"),
}
FULL, QUICK = 10.0, 2.0  # [s] run durations (each scenario's one period; quick: 2 s as the paper's quick runs)


def extension_specs(quick: bool = False, duration_scale: float = 1.0) -> list[RunSpec]:
    """Each extension scenario with its piece ("ext-<name>-with") and without ("ext-<name>-without")."""
    dur = round((QUICK if quick else FULL) * duration_scale, 6)
    specs = []
    for name in EXTENSIONS:
        over = (("trajectory.duration", dur),)
        specs.append(RunSpec(f"ext-{name}-with", name, over, group="extensions"))
        specs.append(RunSpec(f"ext-{name}-without", name, (*over, ("controller.pieces", ())), group="extensions"))
    return specs


def extensions_table(summaries: Mapping[str, Mapping]) -> list[dict]:
    """One row per extension run present in `summaries` (run key -> summary.json content)."""
    rows = []
    for name, (piece, keeps) in EXTENSIONS.items():
        for which in ("with", "without"):
            s = summaries.get(f"ext-{name}-{which}")
            if not s:
                continue
            index = get(s, "manipulability", "index")
            mean, initial = get(s, "manipulability", "mean"), get(s, "manipulability", "initial")
            rows.append(
                {
                    "scenario": name,
                    "piece": piece if which == "with" else "(none)",
                    "keeps": keeps if which == "with" else "",
                    "verdict": s.get("verdict"),
                    "index": index,
                    "index_mean_over_initial": _ratio(mean, initial),
                    "index_final_over_initial": get(s, "manipulability", "final_over_initial"),
                    "base_rotation_max_rad": get(s, "base_attitude", "rotation_max_rad"),
                    "min_clearance_m": get(s, "clearance", "min_m"),
                    "min_clearance_pair": get(s, "clearance", "min_pair"),
                    "min_joint_margin_rad": get(s, "joint_ranges", "min_margin_rad"),
                    "min_joint_margin_joint": get(s, "joint_ranges", "joint"),
                    "max_tracking_error_m": get(s, "tracking", "position_m", "max"),
                    "relaxed_steps": get(s, "solver", "relaxed_steps"),
                    "fallback_steps": (get(s, "solver", "status_counts") or {}).get("fallback", 0),
                }
            )
    return rows


def _ratio(a, b):
    return a / b if isinstance(a, (int, float)) and isinstance(b, (int, float)) and b else None


def extensions_section(summaries: Mapping[str, Mapping]) -> list[str]:
    """The report's "Extensions" section (empty when no extension run is in `summaries`)."""
    rows = extensions_table(summaries)
    if not rows:
        return []
    table = [
        {
            "scenario": r["scenario"],
            "piece": r["piece"],
            "verdict": r["verdict"],
            "index mean / initial": f"{r['index']} {fmt(r['index_mean_over_initial'], '.3f')}",
            "base rotation max [rad]": fmt(r["base_rotation_max_rad"], ".4f"),
            # to 1 um and 3 digits: a pair 0.03 mm inside a 20 mm margin or a joint 1e-8 rad outside must not
            # round to the bound
            "closest pair [mm]": f"{fmt(_mm(r['min_clearance_m']), '.3f')} ({r['min_clearance_pair']})",
            "joint margin [rad]": f"{fmt(r['min_joint_margin_rad'], '.3g')} ({r['min_joint_margin_joint']})",
            "max tracking error [mm]": fmt(_mm(r["max_tracking_error_m"]), ".1f"),
            "relaxed / fallback steps": f"{r['relaxed_steps']} / {r['fallback_steps']}",
        }
        for r in rows
    ]
    return [
        "## Extensions: the paper's future work (issue 15)\n",
        "Each scenario with its controller piece, and again with the paper's QP alone (same task). "
        "Closest pair: the smallest distance of any checked geometry pair over the run (negative: "
        "penetration depth); joint margin: the smallest distance of any joint to the nearer end of "
        "its range (negative: outside); base rotation: the angle the base turned from its start.\n",
        markdown_table(table),
        "",
    ]


def _mm(x):
    return x * 1e3 if isinstance(x, (int, float)) else None
