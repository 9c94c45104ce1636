"""The judge's batched figures are those of one state at a time, bit for bit, its prediction with
the controller's model is that model's own, and the loop judges every step it takes (in batches of
JUDGE_BATCH), whatever ends the run."""

from __future__ import annotations

import numpy as np
import pytest

from mjspace.scenario.toml_io import load_scenario, with_overrides
from mjspace.sim.factory import build_simulation
from mjspace.sim.loop import JUDGE_BATCH, Simulation
from mjspace.sim.plant import PlantState


def _states(name: str, n: int, **over) -> tuple[Simulation, list[PlantState]]:
    """n plant states of a real MuJoCo run (the reset grasp, then 10 ms periods under random
    joint-rate commands up to 0.3 rad/s), and the run's simulation (its judge, its task model)."""
    sim = build_simulation(with_overrides(load_scenario(name), **over))
    sim.reset()
    rng = np.random.default_rng(3)
    states = [sim.plant.state()]
    for _ in range(n - 1):
        sim.plant.command(rng.uniform(-0.3, 0.3, sim.chain.n))
        sim.plant.step(sim.substeps)
        states.append(sim.plant.state())
    return sim, states


@pytest.mark.parametrize("over", [{}, {"model.include_target": False}], ids=["target", "controller-without-target"])
def test_a_batch_is_bit_for_bit_one_state_at_a_time(over):
    """The loop stores batched figures and ``validate`` recomputes them one state at a time: they
    must be equal exactly (validate calls any difference tampering). Batches of 1, 7 and 23."""
    sim, states = _states("circle", 23, **over)
    judge = sim.judge
    single = [judge.model_momentum(s) for s in states]
    for size in (1, 7, 23):
        for start in range(0, len(states), size):
            h, pred, scale, pred_ctl = judge.model_momenta(states[start : start + size])
            for i, (h1, pred1, scale1, pred_ctl1) in enumerate(single[start : start + size]):
                assert h[i].tobytes() == h1.tobytes()
                assert pred[i].tobytes() == pred1.tobytes()
                assert scale[i] == scale1
                assert pred_ctl[i].tobytes() == pred_ctl1.tobytes()
    if over:  # the controller's model without the target predicts another base twist
        assert not np.array_equal(single[5][1], single[5][3])


# The judge's prediction with the controller's model (one pass with the closed chain's) against that
# model's own matrices, made apart: measured over the 103 runs of the full `mjspace paper`
# (2026-12-24), at most 5.6e-15 of a run's peak predicted base twist; the budget leaves 18x that.
CONTROLLER_MODEL_TOL = 1e-13


@pytest.mark.parametrize("over", [{}, {"model.include_target": False}], ids=["target", "controller-without-target"])
def test_the_controllers_prediction_is_its_own_momentum_models(over):
    """The trace's base_twist_pred_controller (the paper's report compares it with the plant's base
    twist) is Eq. 4 with the CONTROLLER's momentum model, -H_bc^-1 H_mc thetadot from
    sim.task.momentum (the target left out where the scenario says so) at each state, to round-off."""
    from mjspace.model.momentum import base_twist_from_joint_rates

    sim, states = _states("circle", 23, **over)
    _, pred, _, pred_ctl = sim.judge.model_momenta(states)
    stack = lambda name: np.array([getattr(s, name) for s in states])  # noqa: E731
    kin = sim.chain.fk(stack("base_pos"), stack("base_R"), stack("theta"))
    expected = base_twist_from_joint_rates(sim.task.momentum.matrices(kin), stack("thetadot"))
    peak = float(np.max(np.linalg.norm(expected, axis=1)))
    assert peak > 1e-3  # the random rates move the base
    assert float(np.max(np.abs(pred_ctl - expected))) <= CONTROLLER_MODEL_TOL * peak
    if over:  # the model without the target is not the closed chain's: the comparison can tell them apart
        assert float(np.max(np.abs(pred - expected))) > 1e3 * CONTROLLER_MODEL_TOL * peak


def test_every_step_is_judged_when_the_run_ends_mid_batch(tmp_path):
    """A run whose step count is no multiple of the batch (0.5 s: 51 steps), and one that faults
    at its first step: every step in the trace has the analytical model's figures."""
    from mjspace.sim.runner import execute

    sc = with_overrides(load_scenario("circle"), **{"trajectory.duration": 0.5})
    out = execute(sc, tmp_path / "short", mcap=False, rerun=False)
    rows = out.result.trace.rows
    assert len(out.result.trace) == 51 and 51 % JUDGE_BATCH != 0 and 51 > JUDGE_BATCH
    for key in ("momentum_model", "base_twist_pred", "base_twist_pred_controller", "momentum_scale"):
        assert np.all(np.isfinite(rows[key])), key
    faulting = with_overrides(sc, **{"plant.abort_tracking_error": 1e-12, "trajectory.duration": 1.0})
    out = execute(faulting, tmp_path / "fault", mcap=False, rerun=False)
    assert out.result.ended == "fault"
    rows = out.result.trace.rows
    assert 1 <= len(out.result.trace) < JUDGE_BATCH
    assert np.all(np.isfinite(rows["momentum_model"])) and np.all(np.isfinite(rows["base_twist_pred"]))
