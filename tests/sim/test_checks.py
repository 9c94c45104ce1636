"""Every validation check on synthetic traces just inside and just outside its budget.

The traces go through mjspace.validation.validate_trace, the one function that `run`
(summary.json), `validate` (the replayed log) and mjspace.testing call. Each figure is put
at one step, 0.1 % below or above its budget, the rest of the trace far inside.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from mjspace.sim.validation import CHECKS, FAIL, PASS, Budgets, validate_trace, verdict

N = 50  # steps
STEP = 17  # where the worst value is planted
INSIDE, OUTSIDE = 1 - 1e-3, 1 + 1e-3


def clean_trace() -> dict[str, np.ndarray]:
    """A trace every check passes by orders of magnitude: the base moves at 1 m/s peak."""
    t = np.arange(N) * 0.01
    hp = np.zeros((N, 6))
    bt = np.zeros((N, 6))
    bt[:, 0] = 1.0  # peak |base twist| = 1
    return {"time": t, "momentum_plant": hp, "momentum_model": hp.copy(), "momentum_scale": np.ones(N),
            "base_twist": bt, "base_twist_pred": bt.copy(), "base_twist_pred_controller": bt.copy(),
            "weld_err_pos": np.zeros(N), "weld_err_rot": np.zeros(N)}


def plant(rows: dict, name: str, value: float) -> dict:
    """Set check `name`'s figure to `value` at STEP (each figure moved on its own)."""
    r = {k: np.array(v, dtype=float) for k, v in rows.items()}
    if name.startswith("linear momentum"):
        r["momentum_plant"][STEP, 0] = r["momentum_model"][STEP, 0] = value
    elif name.startswith("angular momentum"):
        r["momentum_plant"][STEP, 5] = r["momentum_model"][STEP, 5] = value
    elif name.startswith("model vs plant"):
        r["momentum_model"][STEP, 2] += value * r["momentum_scale"][STEP]
    elif name.startswith("predicted base twist"):
        r["base_twist_pred"][STEP, 4] += value  # relative to the peak of 1
    elif name.startswith("controller model"):
        r["base_twist_pred_controller"][STEP, 4] += value
    elif name == "weld violation, position":
        r["weld_err_pos"][STEP] = value
    elif name == "weld violation, rotation":
        r["weld_err_rot"][STEP] = value
    else:  # a new check needs a line here
        raise AssertionError(name)
    return r


NAMES = [name for _key, name, _unit, _f, _needs in CHECKS]
# The budget each check must be held against, written out here (not read from CHECKS): a
# check wired to another's budget (the weld position against the rotation budget) fails.
BUDGET_OF = {
    "linear momentum |P| (plant)": "P",
    "angular momentum |L| about the COM (plant)": "L",
    "model vs plant momentum (relative to |H_bc xdot_b|)": "model_vs_plant",
    "predicted base twist (relative to its peak)": "base_twist",
    "controller model's predicted base twist (relative to peak)": "base_twist",
    "weld violation, position": "weld_pos",
    "weld violation, rotation": "weld_rot",
}
UNIT_OF = {"P": "kg m/s", "L": "N m s", "weld_pos": "m", "weld_rot": "rad", "model_vs_plant": "-", "base_twist": "-"}


def test_every_check_has_its_budget_and_unit():
    assert {name: key for key, name, _u, _f, _n in CHECKS} == BUDGET_OF
    assert all(unit == UNIT_OF[key] for key, _name, unit, _f, _n in CHECKS)


def by_name(rows, budgets=None):
    return {c.name: c for c in validate_trace(rows, budgets)}


def test_the_clean_trace_passes_every_check():
    checks = by_name(clean_trace())
    assert set(checks) == set(NAMES)
    assert all(c.passed for c in checks.values())


@pytest.mark.parametrize("name", NAMES)
def test_just_inside_the_budget_passes(name):
    b = getattr(Budgets(), BUDGET_OF[name])
    c = by_name(plant(clean_trace(), name, INSIDE * b))[name]
    assert c.passed and c.value == pytest.approx(INSIDE * b, rel=1e-9) and c.step == STEP


@pytest.mark.parametrize("name", NAMES)
def test_just_outside_the_budget_fails_and_says_where(name):
    b = getattr(Budgets(), BUDGET_OF[name])
    checks = by_name(plant(clean_trace(), name, OUTSIDE * b))
    c = checks[name]
    assert not c.passed and c.value == pytest.approx(OUTSIDE * b, rel=1e-9)
    assert c.step == STEP and c.time == pytest.approx(STEP * 0.01)
    assert f"step {STEP}" in c.describe() and f"{c.value:.3e}" in c.describe()
    # only this check fails (the two base-twist checks share one budget but not one figure)
    assert [n for n, x in checks.items() if not x.passed] == [name]


@pytest.mark.parametrize("name", NAMES)
def test_each_check_reads_its_own_budget(name):
    """Halve one budget and leave the others: only that check moves (a check wired to another
    check's budget, e.g. the weld position held against the rotation budget, fails this)."""
    key = BUDGET_OF[name]
    b = getattr(Budgets(), key)
    rows = plant(clean_trace(), name, 0.75 * b)
    assert by_name(rows)[name].passed
    tight = Budgets(**{key: 0.5 * b})
    assert not by_name(rows, tight)[name].passed


def test_model_vs_plant_compares_the_model_with_the_plant():
    """Plant and model momentum both drift by the same amount: the drift checks see it, the
    comparison does not; the model alone off by 1e-6: only the comparison sees it."""
    rows = clean_trace()
    rows["momentum_plant"][:, 0] = rows["momentum_model"][:, 0] = 1e-3
    c = by_name(rows)
    assert not c["linear momentum |P| (plant)"].passed and c["model vs plant momentum (relative to |H_bc xdot_b|)"].passed
    rows = clean_trace()
    rows["momentum_model"][STEP, 0] = 1e-6
    c = by_name(rows)
    assert c["linear momentum |P| (plant)"].passed
    assert not c["model vs plant momentum (relative to |H_bc xdot_b|)"].passed


def test_a_base_at_rest_has_no_relative_scale():
    """Below MOVING the model-vs-plant ratio is not formed; the base-twist error is taken
    relative to max(peak, 1e-6 m/s)."""
    rows = clean_trace()
    rows["momentum_scale"][:] = 1e-12
    rows["momentum_model"][STEP, 0] = 1e-12
    assert by_name(rows)["model vs plant momentum (relative to |H_bc xdot_b|)"].passed
    rows = clean_trace()
    rows["base_twist"][:] = rows["base_twist_pred"][:] = rows["base_twist_pred_controller"][:] = 0.0
    rows["base_twist_pred"][STEP, 0] = 2 * Budgets().base_twist * 1e-6
    assert not by_name(rows)["predicted base twist (relative to its peak)"].passed


@pytest.mark.parametrize("name", NAMES)
def test_nan_fails(name):
    c = by_name(plant(clean_trace(), name, math.nan))[name]
    assert not c.passed and c.step == STEP


def test_no_data_fails():
    rows = {k: v[:0] for k, v in clean_trace().items()}
    checks = validate_trace(rows)
    assert checks and not any(c.passed for c in checks)
    assert verdict("completed", False, None, checks)[0] == FAIL


def test_verdict_is_the_strictest_reading():
    ok = validate_trace(clean_trace())
    bad = validate_trace(plant(clean_trace(), NAMES[0], 2 * Budgets().P))
    assert verdict("completed", False, None, ok) == (PASS, [])
    for args, needle in [(("fault", False, "non-finite command", ok), "fault: non-finite command"),
                         (("interrupted", False, None, ok), "not completed"),
                         (("completed", True, None, ok), "welds torn"),
                         (("completed", False, None, bad), "linear momentum"),
                         (("completed", False, None, []), "no validation checks")]:
        word, failed = verdict(*args)
        assert word == FAIL and any(needle in f for f in failed), (args, failed)


@pytest.mark.parametrize("name", ["linear momentum |P| (plant)", "angular momentum |L| about the COM (plant)"])
def test_a_failed_drift_check_names_the_rates_it_was_measured_at(name):
    """A drift check beyond its budget says how fast the joints were commanded (the budgets come
    from runs at 0.5 rad/s, and RK4's drift grows with the rates); one that passes says nothing."""
    b = getattr(Budgets(), BUDGET_OF[name])
    rows = plant(clean_trace(), name, OUTSIDE * b)
    rows["command"] = np.zeros((N, 14))
    rows["command"][STEP, 3] = -2.1
    c = by_name(rows)[name]
    assert not c.passed and "largest commanded joint rate 2.1 rad/s" in c.describe()
    inside = by_name(plant(rows, name, INSIDE * b))[name]
    assert inside.passed and inside.note == "" and "rad/s" not in inside.describe()
