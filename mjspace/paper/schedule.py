"""The order a reproduction's runs go to the pool in: longest first, so its processes finish
together (the longest-processing-time rule) instead of one waiting on a long run that started last.

A run's expected wall time comes from its scenario: control steps x (plant + controller + pieces)
per step, plus set-up. The per-step figures were measured on the 2-core machine (profiles and
wall times of `mjspace paper` runs, 2026-12-24); they set the order only, never a result, so a
faster or slower machine changes nothing but how evenly the pool drains. Checked against the
full mode's wall times (code b0fee0f): measured / expected 0.80 to 1.18 in every group of runs but
the collision runs' (1.15 to 1.36: their piece took 15 to 18 ms a step there, 13 ms in --quick).
"""

from __future__ import annotations

from ..scenario.settings import Scenario
from ..sim.mjcf import PlantSettings

__all__ = ["expected_wall_s"]

PHYSICS_STEP_MS = 0.05  # one RK4 step of the MuJoCo plant (20 per default 10 ms control period)
KINEMATIC_STEP_MS = 0.55  # one step of the kinematic plant: its model pass (compiled) and SO(3) updates
CONTROL_STEP_MS = 0.7  # the controller and the loop's bookkeeping (judge, trace)
PIECE_STEP_MS = {"collision_avoidance": 13.0, "joint_limits": 1.8, "base_attitude": 1.3}  # on top
RUN_S = 0.3  # set-up (grasp kept, model built) and the summary, the extras, the files


def expected_wall_s(sc: Scenario) -> float:
    """Expected wall time [s] of one run of `sc` on the 2-core machine."""
    period = sc.controller.control_period
    steps = sc.trajectory.duration / period
    if sc.plant.kind == "kinematic":
        plant = KINEMATIC_STEP_MS
    else:
        plant = PHYSICS_STEP_MS * period / (sc.plant.timestep or PlantSettings().timestep)
    pieces = sum(PIECE_STEP_MS.get(p, 0.0) for p in sc.controller.pieces)
    return RUN_S + steps * (plant + CONTROL_STEP_MS + pieces) / 1e3
