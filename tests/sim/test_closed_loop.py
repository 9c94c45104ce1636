"""Closed-loop behaviour on the real plant (MuJoCo) with real OSQP: the paper's scenarios.

Full-length runs are marked slow (they still run in CI); each distinct run is made once
per session (conftest.run_cached).
"""

from __future__ import annotations

import numpy as np
import pytest

from mjspace.scenario.toml_io import load_scenario, with_overrides
from mjspace.sim.runner import execute

# The circle is feasible for all three controllers from the second minimum-norm grasp
# branch: the pseudoinverse then needs at most 2.16 rad/s (measured), so 3 rad/s leaves
# margin. From the global minimum-norm grasp the pseudoinverse runs into an elbow
# singularity of the right arm (sigma_min(J) = 0.006, 22 rad/s): README "Starting grasp".
# At up to 3 rad/s the default 0.5 ms RK4 step drifts |P| = 1.0e-7 / 1.1e-7 / 2.4e-7 kg m/s
# over the circle (pi / gp / qp, measured), above the P budget measured on the packaged
# runs at 0.5 rad/s (5.5e-8); the drift falls at RK4's order 4 with the step (pi at 0.25 ms:
# 5.9e-9), so these runs use the step a user would choose for these rates (README "Validation").
FEASIBLE = {"controller.rate_limit": 3.0, "model.grasp_branch": 1, "plant.timestep": 2.5e-4}
# Tracking budgets from the measured servo lag (10 ms servos behind a 5 ms command filter,
# 40/s pose feedback, the base tumbling at up to 0.2 rad/s): pi 0.53 mm / 1.9e-3 rad, gp
# 0.52 mm / 1.9e-3 rad. The QP with the paper's alpha = 35 drives the joints bang-bang at
# the 3 rad/s bound to gain manipulability, and the same lag then costs 3.1 mm / 7.2e-3 rad.
# The 1e-3 rad is not met: README "Tracking and the servo lag".
TRACK = {"pi": (1e-3, 2.5e-3), "gp": (1e-3, 2.5e-3), "qp": (4e-3, 1e-2)}  # ([m], [rad])


@pytest.mark.slow
@pytest.mark.parametrize("method", ["pi", "gp", "qp"])
def test_every_controller_tracks_the_circle_when_feasible(run_cached, method):
    s = run_cached("circle", **FEASIBLE, **{"controller.method": method}).summary
    assert s["ended"] == "completed"
    pos, rot = TRACK[method]
    assert s["tracking"]["position_m"]["max"] <= pos
    assert s["tracking"]["orientation_rad"]["max"] <= rot
    assert s["solver"]["relaxed_steps"] == 0
    failed = [c["name"] for c in s["validation"]["checks"] if not c["passed"]]
    # Bang-bang at the 3 rad/s bound the original plant (RK4 at 0.05 ms, unrefined) drifted
    # |P| = 6.1e-8 kg m/s; with the step refined after command jumps (issue 18, README "The
    # plant") and at 0.25 ms every check holds for the QP too.
    assert not failed and s["verdict"] == "PASS", s["failed"]


@pytest.mark.slow
@pytest.mark.parametrize("name", ["circle", "sine"])
def test_qp_at_default_limit_respects_it_and_reports_relaxation(run_cached, name):
    """At 0.5 rad/s the equality cannot always be met: the QP relaxes, never exceeds the limit."""
    out = run_cached(name)
    s = out.summary
    assert s["ended"] == "completed"
    assert s["controller"] == "qp" and s["joint_rates"]["limit"] == 0.5
    assert s["joint_rates"]["max_commanded"] <= 0.5 + 1e-9
    assert s["joint_rates"]["commanded_limit_violations"] == 0
    cmd = np.asarray(out.result.trace.rows["command"])
    assert np.abs(cmd).max() <= 0.5 + 1e-9
    assert s["solver"]["relaxed_steps"] > 0  # infeasible at 0.5 rad/s on part of the path
    assert s["tracking"]["position_on_relaxed_steps_m"]["max"] is not None
    assert s["solver"]["max_equality_miss"] > 0


@pytest.mark.slow
@pytest.mark.parametrize("name", ["circle", "sine"])
def test_manipulability_term_raises_mean_task_compatibility(run_cached, name):
    with_term = run_cached(name).summary["manipulability"]["ms"]["mean"]
    without = run_cached(name, **{"controller.alpha": 0.0}).summary["manipulability"]["ms"]["mean"]
    assert with_term > without


@pytest.mark.slow
def test_self_motion_raises_mw(run_cached):
    s = run_cached("self_motion").summary
    assert s["ended"] == "completed" and s["verdict"] == "PASS", s["failed"]
    assert s["manipulability"]["mw"]["final_over_initial"] > 1.0
    # the target is held while the arms move
    assert s["tracking"]["position_m"]["max"] < 1e-3


def test_torn_welds_mark_the_run_invalid(tmp_path):
    """Soft welds and a brisk motion stretch the grasp beyond the bound: the run is invalid."""
    sc = with_overrides(load_scenario("sine"), **{"trajectory.duration": 1.0, "plant.weld_tear_pos": 0.005})

    def soften(sim):
        # a 0.2 s weld time constant and impedance 0.5-0.6: a rubber band, not a grasp
        sim.plant.model.eq_solref[:, 0] = 0.2
        sim.plant.model.eq_solimp[:, :2] = [0.5, 0.6]

    out = execute(sc, tmp_path / "torn", mcap=False, rerun=False, setup=soften)
    s = out.summary
    assert s["verdict"] == "FAIL" and s["welds"]["torn"] and "welds torn" in s["failed"]
    assert s["ended"] == "fault" and "weld torn" in s["stopped_at"]["cause"]


def test_a_tilted_target_attitude_is_grasped_and_held(tmp_path):
    """trajectory.attitude (a rotation vector): the plant starts with the target at that attitude,
    the grasp is exact there, and the pseudoinverse holds it (same budget as the level circle)."""
    from mjspace.model.lie import quat_to_mat, so3_exp
    from mjspace.sim.factory import build_simulation

    w = [0.1, -0.15, 0.2]  # [rad], 0.27 rad about a skew axis
    sc = with_overrides(load_scenario("circle"), **FEASIBLE, **{"controller.method": "pi", "trajectory.duration": 0.3,
                                                                "trajectory.attitude": w})
    sim = build_simulation(sc)
    np.testing.assert_allclose(quat_to_mat(sim.reference.quat_at(0.0)), so3_exp(np.array(w)), atol=1e-15)
    assert sim.grasp_residual < 1e-10
    sim.reset()
    np.testing.assert_allclose(sim.plant.state().target_quat, sim.reference.quat_at(0.0), atol=1e-12)
    s = execute(sc, tmp_path, mcap=False, rerun=False).summary
    assert s["ended"] == "completed" and s["validation"]["passed"]
    assert s["tracking"]["orientation_rad"]["max"] <= TRACK["pi"][1]
    assert s["tracking"]["position_m"]["max"] <= TRACK["pi"][0]


def test_fault_checks_find_what_an_entry_by_entry_check_finds():
    """Simulation._fault's one finiteness check over the checked vectors at once, then which one:
    the cause names the vector with a NaN or an infinity, and a huge finite entry (1e200) is none."""
    import types

    from mjspace.scenario.toml_io import load_scenario
    from mjspace.sim.factory import build_simulation

    sim = build_simulation(load_scenario("circle"))
    sim.reset()
    sim._m0 = None
    rec = types.SimpleNamespace(mw=1.0, ms=1.0, weld_err_pos=0.0, weld_err_rot=0.0, track_err_pos=0.0)
    names = {
        "theta": "joint angles",
        "thetadot": "joint rates",
        "base_twist": "base twist",
        "target_pos": "target pose",
    }
    for field in [*names, "command"]:
        for bad in (np.nan, np.inf, -np.inf, 1e200):
            st = sim.plant.state()
            cmd = np.zeros(sim.chain.n)
            (cmd if field == "command" else getattr(st, field))[1] = bad
            cause = sim._fault(st, cmd, rec, 1.0, 1.0)
            if np.isfinite(bad):
                assert cause is None or "non-finite" not in cause, (field, cause)
            else:
                assert cause == f"non-finite {names.get(field, 'command')}", (field, bad, cause)
