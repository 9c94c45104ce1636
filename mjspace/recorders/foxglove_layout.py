"""The Foxglove layout written beside every ``run.mcap`` (``foxglove_layout.json``).

Import it in Foxglove or Lichtblick (Layouts, "Import from file") and open the MCAP:

- a 3D panel with ``/scene`` turned on (the robot's geoms on the ``/tf`` tree), fixed frame
  ``world``, the camera looking at the middle of base, arms and target from the direction the
  Rerun view uses (``rerun_blueprint.EYE_AZIMUTH`` / ``EYE_ELEVATION``: 35 deg from +x toward
  -y, 55 deg above the horizon). Foxglove's camera angles: ``phi`` is the polar angle from +z,
  the eye's azimuth is ``-thetaOffset - 90`` deg (Lichtblick's ``CameraStateSettings``; the
  test ports its formula);
- plots of the tracking error (position [m], rotation [rad]), m^s and m^w, the largest joint
  rate against the limit and all joint rates, and the plant's momentum P and L.

The panel configurations are built with the typed classes of ``foxglove.layouts`` (Foxglove's
SDK, generated from the app's panel schemas) and placed in the classic layout-file format
(``configById`` + a ``layout`` mosaic tree). Not opened in an app in this change: the tests check
its structure and that every plotted path names a field of its channel's schema.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from .rerun_blueprint import EYE_AZIMUTH, EYE_ELEVATION

__all__ = ["foxglove_layout", "write_layout", "camera_for"]


def camera_for(points: np.ndarray) -> dict[str, Any]:
    """Camera target and distance [m] framing these world points (base, arms, target).

    The target is the middle of their bounding box; the distance fits the box's diagonal
    in a 45 degree field of view with a 20 % margin.
    """
    p = np.asarray(points, dtype=float).reshape(-1, 3)
    lo, hi = p.min(axis=0), p.max(axis=0)
    centre = 0.5 * (lo + hi)
    radius = 0.5 * float(np.linalg.norm(hi - lo))
    distance = 1.2 * radius / np.tan(np.radians(22.5))
    return {"target": centre.tolist(), "distance": float(max(distance, 1.0))}


def _plot(fl, title: str, series: list[tuple[str, str]], y_label: str):
    return fl.PlotPanel(
        title=title,
        config=fl.PlotConfig(
            paths=[
                fl.PlotSeries(value=v, label=lab, enabled=True, timestamp_method="receiveTime") for v, lab in series
            ],
            show_legend=True,
            legend_display="floating",
            x_axis_val="timestamp",
            y_axis_label=y_label,
            is_synced=True,
        ),
    )


def _three_d(fl: Any, points: np.ndarray) -> Any:
    """The 3D panel: /scene on, world fixed, the camera on the middle of the system."""
    cam = camera_for(points)
    return fl.ThreeDeePanel(
        title="robot",
        config=fl.ThreeDeeConfig(
            follow_tf="world",
            fixed_frame="world",
            follow_mode="follow-none",
            topics={"/scene": fl.BaseRendererSceneUpdateTopicSettings(visible=True)},
            scene=fl.BaseRendererSceneSettings(
                transforms=fl.BaseRendererTransforms(show_label=False, axis_size=0.15, line_width=1.0)
            ),
            camera_state=fl.ThreeDeeCameraState(
                distance=cam["distance"],
                perspective=True,
                phi=90.0 - EYE_ELEVATION,
                theta_offset=-(EYE_AZIMUTH + 90.0),
                target=(0.0, 0.0, 0.0),
                target_offset=tuple(cam["target"]),
                target_orientation=(0.0, 0.0, 0.0, 1.0),
                fovy=45.0,
                near=0.01,
                far=5000.0,
            ),
        ),
    )


def _panels(fl: Any, joint_names: list[str], points: np.ndarray) -> dict[str, Any]:
    """Panel id -> typed panel."""
    n = len(joint_names)
    return {
        "3D!robot": _three_d(fl, points),
        "Plot!tracking": _plot(
            fl,
            "tracking error",
            [("/mjspace/metrics.track_err_pos", "position [m]"), ("/mjspace/metrics.track_err_rot", "rotation [rad]")],
            "m, rad",
        ),
        "Plot!manipulability": _plot(
            fl, "manipulability", [("/mjspace/metrics.ms", "m^s"), ("/mjspace/metrics.mw", "m^w")], ""
        ),
        "Plot!rate_limit": _plot(
            fl,
            "largest joint rate vs limit [rad/s]",
            [
                ("/mjspace/command.thetadot_max_abs", "max |thetadot| (plant)"),
                ("/mjspace/command.command_max_abs", "max |command|"),
                ("/mjspace/command.rate_limit", "limit"),
            ],
            "rad/s",
        ),
        "Plot!joint_rates": _plot(
            fl, "joint rates [rad/s]", [(f"/mjspace/state.thetadot[{j}]", joint_names[j]) for j in range(n)], "rad/s"
        ),
        "Plot!momentum_P": _plot(
            fl,
            "linear momentum P [kg m/s] (plant)",
            [(f"/mjspace/momentum.momentum_plant[{k}]", f"P_{a}") for k, a in enumerate("xyz")],
            "kg m/s",
        ),
        "Plot!momentum_L": _plot(
            fl,
            "angular momentum L [N m s] (plant, about the COM)",
            [(f"/mjspace/momentum.momentum_plant[{k + 3}]", f"L_{a}") for k, a in enumerate("xyz")],
            "N m s",
        ),
    }


def foxglove_layout(joint_names: list[str], points: np.ndarray) -> dict[str, Any]:
    """The layout as a dict: ``configById``, ``layout`` (mosaic), ``globalVariables``."""
    import foxglove.layouts as fl

    config_by_id = {}
    for pid, panel in _panels(fl, joint_names, points).items():
        d = json.loads(panel.to_json())
        cfg = d.get("config", {})
        if d.get("title"):
            cfg["foxglovePanelTitle"] = d["title"]
        config_by_id[pid] = cfg

    def col(*ids):  # a column of equal rows, as nested binary splits
        if len(ids) == 1:
            return ids[0]
        return {"direction": "column", "first": ids[0], "second": col(*ids[1:]), "splitPercentage": 100.0 / len(ids)}

    layout = {
        "direction": "row",
        "first": "3D!robot",
        "second": {
            "direction": "row",
            "first": col("Plot!tracking", "Plot!manipulability", "Plot!rate_limit"),
            "second": col("Plot!joint_rates", "Plot!momentum_P", "Plot!momentum_L"),
            "splitPercentage": 50.0,
        },
        "splitPercentage": 45.0,
    }
    return {
        "configById": config_by_id,
        "globalVariables": {},
        "userNodes": {},
        "playbackConfig": {"speed": 1.0},
        "layout": layout,
    }


def write_layout(path: Path, joint_names: list[str], points: np.ndarray) -> Path:
    """Write the layout file; returns its path."""
    path.write_text(json.dumps(foxglove_layout(joint_names, points), indent=2) + "\n")
    return path
