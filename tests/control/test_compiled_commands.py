"""The controllers on the compiled evaluator command what they command on the numpy one, to
round-off, in the closed loop: the packaged runs' first 50 control steps, each controller.

Measured (max |difference| over the 50 steps, rad/s), OSQP (the default) / DAQP: circle qp
9.0e-14 / 1.9e-13, sine qp 2.9e-13 / 1.6e-12, self-motion qp 8.4e-14 / 1.2e-13; circle pi
9.7e-14, circle gp 1.0e-13, sine gp 1.5e-13. Budget 1e-11: 6x the worst, far below any
physical effect (the commands are of order 0.1 rad/s), and far above the round-off that the
closed loop carries from step to step.
"""

from __future__ import annotations

import numpy as np
import pytest

from mjspace.scenario.toml_io import load_scenario, with_overrides
from mjspace.sim.factory import build_simulation

STEPS = 50
BUDGET = 1e-11  # [rad/s]


def _commands(name: str, method: str, solver: str, evaluator: str) -> np.ndarray:
    sc = load_scenario(name)
    sc = with_overrides(
        sc,
        **{
            "trajectory.duration": STEPS * sc.controller.control_period,
            "controller.method": method,
            "controller.evaluator": evaluator,
            "controller.solver": solver,
        },
    )
    res = build_simulation(sc).run()
    assert res.ended == "completed"
    return res.trace.array("command")[:STEPS]


@pytest.mark.parametrize(("name", "method", "solver"), [("circle", "qp", "osqp"), ("sine", "qp", "osqp"),
                                                        ("sine", "qp", "daqp"), ("self_motion", "qp", "osqp"),
                                                        ("circle", "pi", "osqp"), ("sine", "gp", "osqp")])  # fmt: skip
def test_compiled_commands_equal_the_numpy_commands(name, method, solver):
    a, b = _commands(name, method, solver, "numpy"), _commands(name, method, solver, "compiled")
    assert a.shape == b.shape == (STEPS, a.shape[1])
    assert np.abs(a - b).max() <= BUDGET
