"""The run folder's layout: one name for each file a run writes (and the readers look for).

runs/<scenario>-<controller>-<UTC time>/
    summary.json     the run's figures and verdict (mjspace.sim.summary)
    timeseries.npz   per-step arrays (mjspace.sim.loop.Trace)
    scenario.toml    every setting, explicit: reruns the run
    run.mcap         Foxglove / MCAP log (mcap_recorder); attachments below
    run.rrd          Rerun log (rerun_recorder)
    foxglove_layout.json   the Foxglove layout for run.mcap (foxglove_layout)
    run.png, run.mp4       `mjspace plot` / `mjspace render` (mjspace.viz)
"""

from __future__ import annotations

__all__ = [
    "SUMMARY",
    "TIMESERIES",
    "SCENARIO",
    "MCAP",
    "RRD",
    "ROBOT_ATTACHMENT",
    "LAYOUT",
    "FIGURE",
    "VIDEO",
    "RUN_FILES",
]

SUMMARY = "summary.json"
TIMESERIES = "timeseries.npz"
SCENARIO = "scenario.toml"
MCAP = "run.mcap"
RRD = "run.rrd"
ROBOT_ATTACHMENT = "space_robot.xml"  # the robot MJCF, as attached to run.mcap
LAYOUT = "foxglove_layout.json"  # written beside run.mcap
FIGURE = "run.png"  # mjspace plot
VIDEO = "run.mp4"  # mjspace render
# a folder holding any of them holds a run (--overwrite removes them all, a stale figure too)
RUN_FILES = (SUMMARY, TIMESERIES, SCENARIO, MCAP, RRD, LAYOUT, FIGURE, VIDEO)
