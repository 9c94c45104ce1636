"""Momentum conservation and model-vs-plant agreement, checked on real MuJoCo runs.

Budgets are the defaults of mjspace.sim.validation.Budgets, measured by `mjspace budgets --write`
(mjspace/sim/budgets.json); the measured figures and margins are in the README ("Validation").
"""

from __future__ import annotations

import numpy as np
import pytest

from mjspace.scenario.toml_io import load_scenario, with_overrides
from mjspace.sim.factory import build_simulation
from mjspace.sim.loop import Simulation
from mjspace.sim.runner import execute
from mjspace.sim.validation import Budgets, validate_trace
from mjspace.testing import assert_fails, assert_valid, push_base, run_scenario


def _checks(outcome):
    return {c.name: c for c in validate_trace(outcome.result.trace.rows)}


@pytest.mark.slow
@pytest.mark.parametrize("name", ["circle", "sine"])
def test_conservation_over_full_runs(run_cached, name):
    """Whole paper trajectories with the default plant and controller: the run PASSes, every
    figure recomputed from its log (mjspace.testing, as a user's suite would)."""
    assert_valid(run_cached(name))


@pytest.mark.slow
@pytest.mark.parametrize("name", ["circle", "sine"])
def test_model_matches_plant_at_every_step(run_cached, name):
    rows = run_cached(name).result.trace.rows
    hp, hm = np.asarray(rows["momentum_plant"]), np.asarray(rows["momentum_model"])
    scale = np.asarray(rows["momentum_scale"])
    moving = scale > 1e-9
    assert moving.mean() > 0.9  # the base really moves on these trajectories
    rel = np.linalg.norm(hp - hm, axis=1)[moving] / scale[moving]
    assert rel.max() <= Budgets().model_vs_plant


def test_external_force_is_reported_as_a_violation(tmp_path):
    """The check can fail: a 1 N push on the base for 0.3 s breaks conservation and the verdict says so."""
    out = run_scenario("self_motion", tmp_path / "pushed", duration=0.3, setup=push_base([1.0, 0, 0, 0, 0, 0], 0, 0.3))
    P = assert_fails(out, "P")
    assert P.value == pytest.approx(0.3, rel=0.05)  # the impulse; the check reports what MuJoCo integrated
    assert out.summary["verdict"] == "FAIL"


@pytest.fixture(scope="module")
def unpushed(tmp_path_factory):
    return run_scenario("circle", tmp_path_factory.mktemp("clean") / "run", duration=0.5)


def test_the_unpushed_run_passes(unpushed):
    assert_valid(unpushed)


@pytest.mark.parametrize("wrench, check, impulse", [
    ([1e-7 / 0.03, 0, 0, 0, 0, 0], "P", 1e-7),  # a linear impulse of 1e-7 N s (the P budget: 5.5e-8)
    ([0, 0, 0, 0, 0, 1e-5 / 0.03], "L", 1e-5),  # an angular impulse of 1e-5 N m s (passed the old 1e-5 budget)
])
def test_impulses_on_the_base_fail(tmp_path, unpushed, wrench, check, impulse):
    """Impulses far below anything a controller would notice, over 30 ms of the circle: the
    measured budgets (README "Validation") catch them; the same run unpushed passes."""
    out = run_scenario("circle", tmp_path / "pushed", duration=0.5, setup=push_base(wrench, 0.1, 0.03))
    c = assert_fails(out, check)
    assert c.value == pytest.approx(impulse, rel=0.05)
    assert c.value > 1.5 * c.budget  # caught with room, not by a hair
    clean = {x.key: x for x in assert_valid(unpushed).values()}[check]
    assert clean.value < c.budget / 10


def _drift_for_step(dt: float, duration: float = 0.2) -> float:
    """Momentum drift of a fixed self-motion command integrated with RK4 at step dt."""
    sc = with_overrides(load_scenario("self_motion"), **{"plant.timestep": dt, "controller.control_period": 0.0064})
    sim = build_simulation(sc)
    # One model for every step: a 10 ms weld time constant is above MuJoCo's 2 dt floor at
    # every step studied, so MuJoCo does not quietly soften it at the larger steps.
    sim.plant.model.eq_solref[:, 0] = 0.01
    sim.reset()
    st = sim.plant.state()
    pos, R, tw = sim.reference_at(0.0)
    terms = sim.task.terms(st.base_pos, st.base_R, st.theta, pos, R, tw)
    # a brisk self-motion: the null-space direction of the gradient, 0.4 rad/s peak
    null = np.eye(terms.J.shape[1]) - sim.task.pinv(terms) @ terms.J
    cmd = null @ terms.grad
    cmd *= 0.4 / np.abs(cmd).max()
    sim.plant.command(cmd)
    sim.plant.step(int(round(duration / dt)), refine=False)  # the step studied, unrefined
    h, _ = sim.plant.momentum()
    return float(np.linalg.norm(h))


def test_drift_converges_at_rk4_order():
    """Drift against time step for RK4: halving the step divides the drift by ~2^4."""
    steps = [3.2e-3, 1.6e-3, 8e-4]
    drift = [_drift_for_step(dt) for dt in steps]
    ratios = [drift[i] / drift[i + 1] for i in range(len(drift) - 1)]
    orders = np.log2(ratios)
    # measured (README): |h| 4.5e-5, 6.1e-7, 1.6e-8 kg m/s after 0.2 s, orders 6.2 and 5.2
    # (pre-asymptotic, above RK4's 4). Below these steps the drift meets a floor of ~5e-9
    # that depends neither on the step nor on MuJoCo's solver tolerance.
    assert all(o > 3.5 for o in orders), (drift, orders)


def test_a_controller_model_without_the_target_is_caught(tmp_path):
    """The paper's Eq. 3 read without the target: the plant (which has it) shows the misprediction."""
    sc = with_overrides(load_scenario("circle"), **{"trajectory.duration": 1.0, "model.include_target": False})
    checks = _checks(execute(sc, tmp_path / "nt", mcap=False, rerun=False))
    assert checks["predicted base twist (relative to its peak)"].passed  # the judge's model has the target
    ctl = checks["controller model's predicted base twist (relative to peak)"]
    assert not ctl.passed and ctl.value > 0.1  # measured 0.47
