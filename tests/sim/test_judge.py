"""The judge's batched figures are those of one state at a time, bit for bit, and the loop
judges every step it takes (in batches of JUDGE_BATCH), whatever ends the run."""

from __future__ import annotations

import numpy as np
import pytest

from mjspace.scenario.toml_io import load_scenario, with_overrides
from mjspace.sim.factory import build_simulation
from mjspace.sim.judge import Judge
from mjspace.sim.loop import JUDGE_BATCH
from mjspace.sim.plant import PlantState


def _states(name: str, n: int, **over) -> tuple[Judge, list[PlantState]]:
    """n plant states of a real MuJoCo run (the reset grasp, then 10 ms periods under random
    joint-rate commands up to 0.3 rad/s), and the run's judge."""
    sim = build_simulation(with_overrides(load_scenario(name), **over))
    sim.reset()
    rng = np.random.default_rng(3)
    states = [sim.plant.state()]
    for _ in range(n - 1):
        sim.plant.command(rng.uniform(-0.3, 0.3, sim.chain.n))
        sim.plant.step(sim.substeps)
        states.append(sim.plant.state())
    return sim.judge, states


@pytest.mark.parametrize("over", [{}, {"model.include_target": False}], ids=["target", "controller-without-target"])
def test_a_batch_is_bit_for_bit_one_state_at_a_time(over):
    """The loop stores batched figures and ``validate`` recomputes them one state at a time: they
    must be equal exactly (validate calls any difference tampering). Batches of 1, 7 and 23."""
    judge, states = _states("circle", 23, **over)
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
