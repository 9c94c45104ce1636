"""The default QP controller (OSQP) over whole runs: every packaged scenario and every QP run of the
paper's reproduction (baseline, the alpha sweep and the ablation readings, at full length) solves
every step, and the logs and the summary say so step by step.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
from mcap.reader import make_reader

from mjspace.paper.experiments import plan
from mjspace.scenario.toml_io import load_scenario, with_overrides
from mjspace.sim.runner import execute


def _overrides(spec) -> dict:
    """The spec's overrides that differ from its packaged scenario (so runs shared with other tests are
    made once), with the starting grasp as the paper's runner sets it."""
    sc = load_scenario(spec.scenario)
    over = {}
    for key, value in spec.overrides:
        table, field = key.split(".")
        if getattr(getattr(sc, table), field) != value:
            over[key] = value
    if spec.grasp == "second":
        over["model.grasp_branch"] = 1
    return over


# on MuJoCo: the paper's own (the kinematic plant's repeats take 4-6 times as long and see the same controller)
QP_RUNS = [s for s in plan(groups=()) if dict(s.overrides).get("controller.method") == "qp"]


def test_the_paper_qp_runs_are_the_packaged_scenarios_and_the_readings():
    keys = {s.key for s in QP_RUNS}
    assert {"baseline-self_motion-qp", "baseline-circle-qp", "baseline-sine-qp"} <= keys
    assert len([k for k in keys if "alpha=" in k and k.startswith("baseline")]) == 4
    assert len(QP_RUNS) == 19  # 3 baseline, 4 more alphas, 4 readings x 3 scenarios


@pytest.mark.slow
@pytest.mark.parametrize("spec", QP_RUNS, ids=[s.key for s in QP_RUNS])
def test_osqp_solves_every_step_of_every_paper_run(run_cached, spec):
    """0 capped, 0 failed solves and 0 fallback steps, at least one solve per control step."""
    s = run_cached(spec.scenario, **_overrides(spec)).summary
    so = s["solver"]
    assert s["parameters"]["controller"]["solver"] == "osqp"  # the default
    assert so["capped_solves"] == so["failed_solves"] == so["fallback_steps"] == 0, so
    assert "fallback" not in so["status_counts"]
    steps = s["steps"] - 1  # the last row commands nothing
    assert steps <= so["solves"] <= 1.05 * steps  # one solve a step, two where feasibility changes


def test_every_step_record_carries_its_solves(tmp_path):
    """Each step's MCAP record has its status, iterations, solves, capped and failed solves, and each
    solve's problem, verdict and iterations; the summary's counts are their sums."""
    sc = with_overrides(load_scenario("circle"), **{"trajectory.duration": 1.5})
    out = execute(sc, tmp_path / "run", mcap=True, rerun=False)
    with open(tmp_path / "run" / "run.mcap", "rb") as f:
        reader = make_reader(f)
        cmd = [json.loads(m.data) for _s, _c, m in reader.iter_messages(topics=["/mjspace/command"])]
    with open(tmp_path / "run" / "run.mcap", "rb") as f:
        metrics = [json.loads(m.data) for _s, _c, m in make_reader(f).iter_messages(topics=["/mjspace/metrics"])]
    assert len(cmd) == len(metrics) == out.summary["steps"]
    extra = [m["extra"] for m in metrics]
    so = out.summary["solver"]
    assert sum(e["solver_solves"] for e in extra) == so["solves"] > 0
    assert sum(e["solver_capped"] for e in extra) == so["capped_solves"]
    assert sum(e["solver_failed"] for e in extra) == so["failed_solves"]
    iters = np.array([c["solver_iterations"] for c in cmd[:-1]])
    assert np.median(iters) == so["iterations_per_step"]["median"] and iters.max() == so["iterations_per_step"]["max"]
    statuses = [c["solver_status"] for c in cmd[:-1]]
    assert {"solved", "relaxed"} <= set(statuses)  # this stretch of the circle has both kinds of step
    for c, e in zip(cmd[:-1], extra):
        calls = [part.split() for part in e["solver_calls"].split(", ")]
        assert len(calls) == e["solver_solves"]
        assert sum(int(it) for _, _, it in calls) == c["solver_iterations"]
        # a solved step's command is Eq. 22's solution; a relaxed step's the relaxed problem's, and Eq. 22,
        # if it was tried, had none (here: the solver proved it infeasible)
        eq22 = [v for p, v, _ in calls if p == "eq22"]
        if c["solver_status"] == "solved":
            assert calls[-1][:2] == ["eq22", "solved"]
        else:
            assert ["relaxed", "solved"] in [cl[:2] for cl in calls] and eq22 in ([], ["infeasible"])


# Closed-loop summaries of OSQP's and DAQP's runs, each in its own loop: the commands differ by
# <= 6.3e-11 rad/s per step (test_qp.py), and the loops stay that close; measured on the full
# circle and sine: position error max 3e-13 m apart, the step counts equal.
SUMMARY_RTOL = 1e-8


@pytest.mark.slow
@pytest.mark.parametrize("name", ["circle", "sine"])
def test_osqp_and_daqp_runs_have_the_same_summary(run_cached, name):
    a, b = run_cached(name).summary, run_cached(name, **{"controller.solver": "daqp"}).summary
    assert a["parameters"]["controller"]["solver"] == "osqp" and b["parameters"]["controller"]["solver"] == "daqp"
    assert a["solver"]["status_counts"] == b["solver"]["status_counts"]
    assert a["solver"]["solves"] == b["solver"]["solves"]
    for path in (
        ("tracking", "position_m", "max"),
        ("tracking", "position_m", "rms"),
        ("tracking", "orientation_rad", "max"),
        ("manipulability", "ms", "mean"),
        ("manipulability", "mw", "final_over_initial"),
        ("joint_rates", "max_actual"),
    ):
        x, y = a, b
        for k in path:
            x, y = x[k], y[k]
        assert abs(x - y) <= SUMMARY_RTOL * abs(y), (path, x, y)
