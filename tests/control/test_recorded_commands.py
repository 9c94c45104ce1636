"""Today's controllers command bit for bit what was recorded: the packaged scenarios' runs, the
first 50 control steps of each: qp with DAQP and with OSQP, pi, gp.

pi and gp: recorded with commit 813855b, before the controllers became compositions of pieces.
qp: re-recorded with issue 14's formulation (Eq. 22 without slack where feasible, else the
least-squares relaxed problem; OSQP the default), after its equality tests passed
(tests/control/test_qp.py). Against the 813855b recording: the circle's and the self-motion's
first 50 steps are feasible, and DAQP's commands there differ from the exact-L1 formulation's
by 7.8e-14 and 2.9e-13 rad/s (the same optimum, other rows); the sine starts infeasible (0.77
rad/s: another relaxation), and the old OSQP recording (0.19 rad/s) was of a formulation OSQP
could not solve. The scenario TOMLs' slack_weight became relax_damping = 1e-4.

Bit for bit, not to a tolerance: the pieces stack the same numbers into the same QP and
the solvers see the same data, so any difference is a change of behaviour. The runs use the
plant of that commit (its MJCF, kept in data/plant_813855b: RK4 at 0.05 ms, no drive
armature, no step refinement), so that the plant of issue 18 does not enter the comparison,
and the numpy evaluator of that commit (``controller.evaluator = "numpy"``): the compiled one
agrees with it to round-off, not bit for bit (tests/control/test_compiled_commands.py).
"""

from __future__ import annotations

import tomllib
from pathlib import Path

import numpy as np
import pytest

from mjspace.scenario.toml_io import scenario_from_dict, with_overrides
from mjspace.sim.factory import build_simulation

HERE = Path(__file__).resolve().parent
DATA = np.load(HERE / "data" / "recorded_commands.npz")
OLD_PLANT = HERE / "data" / "plant_813855b" / "scene.xml"
RUNS = sorted({k.split("/")[0] for k in DATA.files})
STEPS = 50


@pytest.mark.parametrize("run", RUNS)
def test_commands_equal_the_recorded_run(run):
    sc = scenario_from_dict(tomllib.loads(str(DATA[f"{run}/scenario_toml"])), source=run)
    sc = with_overrides(sc, **{"trajectory.duration": STEPS * sc.controller.control_period, "controller.evaluator": "numpy"})
    sim = build_simulation(sc, OLD_PLANT)
    sim.plant.refine_after_jumps = False
    res = sim.run()
    assert res.ended == "completed"
    got = res.trace.array("command")[:STEPS]
    want = DATA[f"{run}/command"][:STEPS]
    assert got.shape == want.shape
    assert np.array_equal(got, want), f"max difference {np.abs(got - want).max():.3g} rad/s"
