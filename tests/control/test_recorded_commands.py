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
sine-qp (DAQP; its 50 steps all relaxed) re-recorded when the relaxed problem's rows moved to the
measured grasp (issue 15, pieces/closed_chain.py): its commands moved by up to 1.6e-3 rad/s; the
other runs' 50 steps are Eq. 22's (or pi, gp) and equal their recording as before. Re-recorded again
when those rows came to be turned from the identity attitude's (ClosedChainRows.turned: the same rows,
other round-off, tests/control/test_closed_chain_rows.py): moved by 1.67e-12 rad/s.

Bit for bit, not to a tolerance: the pieces stack the same numbers into the same QP and
the solvers see the same data, so any difference is a change of behaviour. The runs use the
plant of that commit (its MJCF, kept in data/plant_813855b: RK4 at 0.05 ms, no drive
armature, no step refinement), so that the plant of issue 18 does not enter the comparison,
and the numpy evaluator of that commit (``controller.evaluator = "numpy"``): the compiled one
agrees with it to round-off, not bit for bit (tests/control/test_compiled_commands.py).

Bit for bit holds with the libraries the recording was made with (RECORDED_WITH), on a machine
whose SIMD level is the recording's (RECORDED_ON): numpy's dispatch and OpenBLAS's kernels follow
it. On an AVX2 machine without AVX-512 (OpenBLAS's Haswell kernel, 2026-12-23; the recordings had
held bit for bit on the machines before it) the commands stood 7.5e-14 (circle-pi) to 1.94e-12
rad/s (sine-qp, its recording's libraries and all) from the recordings: recorded again there
(code 2527bf9, the libraries of AVX2_WITH; data/recorded_commands_avx2.npz), held bit for bit on
such machines and to the budget against the first recordings. Another release of one of the
libraries changes the floating-point operations under the same code: MuJoCo
4.2.0 against 4.0.1 moved the commands by 7.7e-14 to 1.74e-12 rad/s (sine-qp the most) over
the 50 steps. With other versions the test holds the commands to ROUND_OFF_BUDGET = 1e-10
rad/s: 57x that drift, and 8.5x below the smallest effect of a change of behaviour measured on
these runs (the feedback gain scaled by 1 + 1e-6 moves them by 8.5e-10 (circle-pi) to 3.9e-7
rad/s (sine-qp)).
"""

from __future__ import annotations

import tomllib
from importlib.metadata import version
from pathlib import Path

import numpy as np
import pytest

from mjspace.bench.machine import simd_level
from mjspace.scenario.toml_io import scenario_from_dict, with_overrides
from mjspace.sim.factory import build_simulation

HERE = Path(__file__).resolve().parent
DATA = np.load(HERE / "data" / "recorded_commands.npz")
OLD_PLANT = HERE / "data" / "plant_813855b" / "scene.xml"
RUNS = sorted({k.split("/")[0] for k in DATA.files})
STEPS = 50
# The libraries under the plant, the controllers and the solvers when the commands were recorded.
RECORDED_WITH = {"mujoco": "4.0.1", "numpy": "2.4.6", "scipy": "1.17.1", "osqp": "1.1.3", "daqp": "0.11.0"}
RERECORDED_WITH = {"sine-qp": {**RECORDED_WITH, "mujoco": "4.2.0"}}  # runs recorded again since (docstring)
RECORDED_ON = "avx512"  # the SIMD level of the machines the recordings held bit for bit on (docstring)
AVX2 = np.load(HERE / "data" / "recorded_commands_avx2.npz")  # every run, recorded again on AVX2
AVX2_WITH = {**RECORDED_WITH, "mujoco": "4.2.0"}
ROUND_OFF_BUDGET = 1e-10  # [rad/s] with other library versions or SIMD level (module docstring)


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
    diff = np.abs(got - want).max()
    level, installed = simd_level(), _installed()
    if level == "avx2" and installed == AVX2_WITH:
        d = np.abs(got - AVX2[f"{run}/command"]).max()
        assert np.array_equal(got, AVX2[f"{run}/command"]), f"max difference {d:.3g} rad/s from the AVX2 recording"
        assert diff <= ROUND_OFF_BUDGET, f"the AVX2 recording {diff:.3g} rad/s from the first"
    elif level == RECORDED_ON and installed == RERECORDED_WITH.get(run, RECORDED_WITH):
        assert np.array_equal(got, want), f"max difference {diff:.3g} rad/s with the recording's libraries"
    else:
        assert diff <= ROUND_OFF_BUDGET, (
            f"max difference {diff:.3g} rad/s > {ROUND_OFF_BUDGET} (libraries {installed}, SIMD {level})"
        )


def _installed() -> dict[str, str]:
    return {name: version(name) for name in RECORDED_WITH}
