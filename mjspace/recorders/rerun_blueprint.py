"""The default Rerun blueprint of a run, and the joint-group limits it plots.

The 3D view is framed on the first state (``eye_for``): from above, in front of the base on the
-y side (azimuth -35 deg from +x, elevation 55 deg), so both shoulders (on the base's +x
corners) stay in sight, the arms reaching along +x at y = +-0.86 m separate on screen, and the
target (x ~ 2.5 m) sits in front of the base, not behind it. Views from -y at 50-65 deg
elevation hid the far shoulder behind the base (screenshots looked at). Rerun shows one text
document per view, so each document gets its own text view.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from .rerun_columns import LIMIT_PLOTS

__all__ = ["DOCS", "EYE_AZIMUTH", "EYE_ELEVATION", "eye_for", "joint_group", "group_limits", "default_blueprint"]

DOCS = ("run", "manipulability", "summary")  # docs/<name>, one text view each
EYE_AZIMUTH, EYE_ELEVATION = -35.0, 55.0  # [deg]


def eye_for(points: np.ndarray) -> tuple[list[float], list[float]]:
    """Eye position and look target [m]: the bounding sphere of these world points fills a 45 deg view."""
    p = np.asarray(points, dtype=float).reshape(-1, 3)
    lo, hi = p.min(axis=0), p.max(axis=0)
    look = 0.5 * (lo + hi)
    radius = max(0.5 * float(np.linalg.norm(hi - lo)), 1.0)
    dist = radius / np.tan(np.radians(22.5))
    az, el = np.radians(EYE_AZIMUTH), np.radians(EYE_ELEVATION)
    d = np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])
    return (look + dist * d).tolist(), look.tolist()


def joint_group(name: str) -> str:
    """A joint's group: its name before the last '/' (the arm), or '' without one."""
    return name.rsplit("/", 1)[0] if "/" in name else ""


def group_limits(joint_names: list[str], limits: np.ndarray) -> dict[str, list[float]]:
    """The distinct rate limits [rad/s] of each joint group, in joint order."""
    out: dict[str, list[float]] = {}
    for name, lim in zip(joint_names, limits):
        vals = out.setdefault(joint_group(name), [])
        if float(lim) not in vals:
            vals.append(float(lim))
    return out


def default_blueprint(groups: list[str], group_origin: Any, points: np.ndarray) -> Any:
    """3D view (framed on ``points``) and one text view per document, beside the plots.

    groups: joint groups in order; group_origin(group) -> the entity path of its rate plot.
    """
    import rerun.blueprint as rrb

    def ts(origin: str, name: str) -> Any:
        return rrb.TimeSeriesView(origin=origin, name=name)

    rows = [
        rrb.Tabs(ts("plots/manipulability/ms", "m^s"), ts("plots/manipulability/mw", "m^w")),
        rrb.Tabs(
            ts("plots/tracking/position", "tracking error [m]"), ts("plots/tracking/rotation", "tracking error [rad]")
        ),
    ]
    if groups:
        rows.append(rrb.Tabs(*(ts(group_origin(g), f"joint rates {g}".strip() + " [rad/s]") for g in groups)))
    rows.append(
        rrb.Tabs(
            ts("plots/momentum/linear", "|P|"),
            ts("plots/momentum/angular", "|L|"),
            ts("plots/weld/position", "weld [m]"),
            ts("plots/weld/rotation", "weld [rad]"),
        )
    )
    rows.append(rrb.Tabs(*(ts(path, title) for path, title, *_ in LIMIT_PLOTS)))
    eye, look = eye_for(points)
    robot = rrb.Spatial3DView(
        origin="world",
        name="robot",
        eye_controls=rrb.EyeControls3D(kind=rrb.Eye3DKind.Orbital, position=eye, look_target=look, eye_up=[0, 0, 1]),
    )
    docs = rrb.Tabs(*(rrb.TextDocumentView(origin=f"docs/{d}", name=d) for d in DOCS))
    return rrb.Blueprint(
        rrb.Horizontal(rrb.Vertical(robot, docs, row_shares=[5, 1]), rrb.Vertical(*rows), column_shares=[3, 2]),
        rrb.TimePanel(timeline="sim_time"),
        rrb.SelectionPanel(state="collapsed"),
        collapse_panels=False,
    )
