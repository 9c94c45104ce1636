"""The 5 ms-servo sensitivity setting's RK4 step: converged for every figure the report reads.

5 ms servos double every servo gain; the setting runs RK4 at half the default 0.5 ms step
(mjspace/paper/readings.py). Measured over the six full-length runs against a 0.025 ms step
(README, "Throughput"): the same verdicts, the time-mean m^s (the sensitivity table's figure)
equal to a relative 3.1e-9, the worst tracking error to 1.8e-8, the largest linear-momentum
drift 1.0e-8 kg m/s (budget 5.5e-8). At 0.5 ms the circle with the pseudoinverse FAILs on P
(6.7e-8) and the sine with gradient projection reaches 1.8e-7.
"""

from __future__ import annotations

import pytest

from mjspace.paper.experiments import _scenario_of, plan
from mjspace.scenario.toml_io import with_overrides
from mjspace.sim.runner import execute
from mjspace.sim.validation import Budgets

# Relative agreement of the run figures with a 4x finer step: measured 3.1e-9 (m^s mean) and
# 1.8e-8 (worst tracking error) over full runs; 1e-6 is 300x that and still 1000x below the
# smallest gap between two methods' means in the sensitivity table (about 1e-3).
_RELATIVE = 1e-6


@pytest.mark.slow
def test_the_5ms_servo_step_is_converged_through_the_sines_worst_event(tmp_path):
    """sine with gradient projection, the setting's hardest run: joint rates up to 31 rad/s at
    t = 0.6 to 0.8 s and the P drift's jump at t = 1.1 s, both inside the first 1.5 s."""
    spec = next(s for s in plan() if s.key == "sens-servo-5ms-sine-gp")
    sc = with_overrides(_scenario_of(spec), **{"trajectory.duration": 1.5})
    h = sc.plant.timestep
    assert h == 2.5e-4 and sc.plant.servo_time_constant == 0.005
    runs = {}
    for name, step in (("setting", h), ("finer", h / 4)):
        runs[name] = execute(with_overrides(sc, **{"plant.timestep": step}), tmp_path / name, mcap=False, rerun=False)
    a, b = runs["setting"].summary, runs["finer"].summary
    for fig in (("manipulability", "ms", "mean"), ("tracking", "position_m", "max"), ("joint_rates", "max_commanded")):
        x, y = a, b
        for k in fig:
            x, y = x[k], y[k]
        assert abs(x - y) <= _RELATIVE * abs(y), (fig, x, y)
    assert a["joint_rates"]["max_commanded"] > 20.0  # the event is in the window
    budgets = Budgets()
    assert a["momentum"]["max_abs_P"] <= budgets.P, a["momentum"]
    assert a["momentum"]["max_abs_L"] <= budgets.L, a["momentum"]
