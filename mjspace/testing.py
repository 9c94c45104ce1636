"""Validation as a library for your own tests: assert that a run conserves momentum and
matches the analytical model within the measured budgets.

    from mjspace.testing import assert_valid, run_scenario

    def test_my_scenario(tmp_path):
        run = run_scenario("my_case.toml", tmp_path / "run", duration=2.0)
        assert_valid(run)  # PASS, or an AssertionError naming the check, the step and the figures

:func:`assert_valid` validates the run folder the way ``mjspace validate`` does (every
figure recomputed from the logged states, stored figures held against the recomputation),
so a test sees exactly the verdict a user's script would. :func:`push_base` makes a run
that must fail (an external impulse on the base), for tests that show a check can fail.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np

from .scenario.settings import Scenario
from .sim.replay import RunValidation, validate_run
from .sim.runner import RunOutcome, execute
from .sim.validation import Budgets, Check

__all__ = ["ValidationFailure", "run_scenario", "validate", "assert_valid", "assert_fails", "push_base"]


class ValidationFailure(AssertionError):
    """A run that does not PASS; `result` holds every check and reason."""

    def __init__(self, result: RunValidation):
        self.result = result
        reasons = "\n  ".join(result.failed)
        super().__init__(f"mjspace validation of {result.run_dir}: {result.verdict}\n  {reasons}")


def run_scenario(
    scenario: str | Path | Scenario,
    out_dir: str | Path,
    *,
    duration: float | None = None,
    overrides: dict | None = None,
    setup: Callable | None = None,
    logs: bool = False,
    model_path: str | Path | None = None,
) -> RunOutcome:
    """Run a scenario (packaged name, .toml path or Scenario) into `out_dir`.

    duration: [s] replaces trajectory.duration; overrides: dotted scenario fields
    ({"controller.method": "pi"}); setup(sim): called on the built Simulation before the run
    (e.g. :func:`push_base`); logs: also write run.mcap and run.rrd (timeseries.npz, which
    validation reads, is always written); model_path: the MJCF the plant runs (default: the
    scenario's robot's own file).
    """
    from .scenario.toml_io import load_scenario, with_overrides

    sc = scenario if isinstance(scenario, Scenario) else load_scenario(str(scenario))
    over = dict(overrides or {})
    if duration is not None:
        over["trajectory.duration"] = duration
    if over:
        sc = with_overrides(sc, **over)
    return execute(sc, Path(out_dir), mcap=logs, rerun=logs, setup=setup, model_path=model_path)


def validate(run: RunOutcome | str | Path, budgets: Budgets | None = None) -> RunValidation:
    """The verdict of a run (an outcome or a run folder), recomputed from its logged states."""
    return validate_run(run.out_dir if isinstance(run, RunOutcome) else Path(run), budgets)


def assert_valid(run: RunOutcome | str | Path, budgets: Budgets | None = None) -> dict[str, Check]:
    """Raise ValidationFailure unless the run PASSes; return its checks by name."""
    result = validate(run, budgets)
    if not result.passed:
        raise ValidationFailure(result)
    return {c.name: c for c in result.checks}


def assert_fails(run: RunOutcome | str | Path, check: str, budgets: Budgets | None = None) -> Check:
    """Raise AssertionError unless the run FAILs and the check named `check` (a Budgets field
    such as "P", or the check's full name) is among the reasons; return that check."""
    result = validate(run, budgets)
    hits = [c for c in result.checks if not c.passed and check in (c.key, c.name)]
    if result.passed or not hits:
        table = "\n  ".join(c.describe() for c in result.checks)
        raise AssertionError(f"expected {result.run_dir} to FAIL check {check!r}; verdict {result.verdict}:\n  {table}")
    return hits[0]


def push_base(wrench: np.ndarray | list[float], start: float, duration: float) -> Callable:
    """A run `setup` that applies `wrench` = [force (3) N; torque (3) N m] (inertial frame, at the
    base's centre of mass) for `duration` [s] from `start` [s]: an impulse of wrench x duration.

    The wrench acts over whole control periods (the plant steps one period at a time); a
    duration that is not a multiple of the control period is rounded to one.
    """
    w = np.asarray(wrench, dtype=float)

    def setup(sim) -> None:
        plant, step = sim.plant, sim.plant.step
        T = sim.scenario.controller.control_period

        def pushed_step(n: int = 1):
            t = float(plant.data.time)
            on = start - 1e-9 <= t < start + duration - 0.5 * T
            plant.data.xfrc_applied[plant.base_body] = w if on else 0.0
            return step(n)

        plant.step = pushed_step

    return setup
