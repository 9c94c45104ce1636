"""Faults at run time: whatever happens, a clear cause, a finished log and a summary that says where."""

from __future__ import annotations

import json
import os
import signal

import numpy as np
import pytest
from mcap.reader import make_reader

from mjspace.control import Command
from mjspace.scenario.toml_io import load_scenario, with_overrides
from mjspace.sim.factory import build_simulation
from mjspace.sim.loop import Simulation
from mjspace.sim.runner import execute


def _short(name, **over):
    return with_overrides(load_scenario(name), **{"trajectory.duration": 0.5, **over})


def test_nan_command_stops_the_run_with_the_step_and_cause(tmp_path):
    def poison(sim: Simulation):
        real = sim.controller

        class Poisoned:
            needs_gradient = real.needs_gradient

            def __call__(self, terms):
                cmd = real(terms)
                if self.calls == 7:
                    cmd = Command(thetadot=np.full_like(cmd.thetadot, np.nan), status="solved")
                self.calls += 1
                return cmd

            calls = 0

        sim.controller = Poisoned()

    out = execute(_short("circle"), tmp_path / "nan", mcap=True, rerun=True, setup=poison)
    s = out.summary
    assert s["ended"] == "fault" and s["verdict"] == "FAIL"
    assert s["stopped_at"]["step"] == 7 and "non-finite command" in s["stopped_at"]["cause"]
    # the logs are finished and hold every step up to the fault
    with open(tmp_path / "nan" / "run.mcap", "rb") as f:
        summary = make_reader(f).get_summary()
    counts = {summary.channels[k].topic: v for k, v in summary.statistics.channel_message_counts.items()}
    assert counts["/mjspace/command"] == 8
    assert json.loads((tmp_path / "nan" / "summary.json").read_text())["ended"] == "fault"


def test_reference_leaving_the_workspace_is_detected(tmp_path):
    """A sine running out at 1 m/s leaves the arms' reach: the run stops instead of following."""
    sc = with_overrides(load_scenario("sine"), **{"trajectory.speed": 1.0, "trajectory.duration": 4.0})
    s = execute(sc, tmp_path / "away", mcap=False, rerun=False).summary
    assert s["ended"] == "fault"
    assert "left the workspace" in s["stopped_at"]["cause"]
    assert s["stopped_at"]["time"] < 4.0


def test_near_singular_jacobian_is_damped():
    sim = build_simulation(_short("self_motion"))
    theta = np.zeros(sim.chain.n)  # joints 1 and 3 (and 5, 7) aligned: J loses rank
    terms = sim.task.terms(np.zeros(3), np.eye(3), theta, np.array([2.5, 0, 0]), np.eye(3), np.zeros(6),
                           need_gradient=False)
    thr = sim.scenario.controller.damping_threshold
    assert terms.sigma_min < thr
    assert terms.damping == pytest.approx(thr**2 - terms.sigma_min**2)
    Jp = sim.task.pinv(terms)
    assert np.all(np.isfinite(Jp))
    # damped least squares: the gain of the pseudoinverse is bounded by 1 / (2 threshold)
    assert np.linalg.norm(Jp, 2) <= 1.0 / (2 * np.sqrt(terms.damping)) * (1 + 1e-9)


def test_infeasible_limit_relaxes_and_carries_on(tmp_path):
    s = execute(_short("circle", **{"controller.rate_limit": 0.05}), tmp_path / "tight", mcap=False,
                rerun=False).summary
    assert s["ended"] == "completed"
    assert s["solver"]["relaxed_steps"] >= s["steps"] - 2
    assert s["joint_rates"]["max_commanded"] <= 0.05 + 1e-9


@pytest.mark.parametrize("signum", [signal.SIGTERM, signal.SIGINT])
def test_a_signal_mid_step_ends_the_run_at_the_step_boundary(tmp_path, signum):
    """SIGTERM or Ctrl-C while the controller is busy on step 7: step 7 still completes in the
    trace, the summary and the MCAP alike (before, the signal could land between the trace and
    the log, leaving the summary one step ahead of the MCAP), and the run ends interrupted."""

    def signal_on_step_7(sim: Simulation):
        real = sim.controller

        class Signalling:
            needs_gradient = real.needs_gradient
            calls = 0

            def __call__(self, terms):
                if self.calls == 7:
                    os.kill(os.getpid(), signum)
                self.calls += 1
                return real(terms)

        sim.controller = Signalling()

    out = execute(_short("circle"), tmp_path / "sig", mcap=True, rerun=False, setup=signal_on_step_7)
    s = json.loads((tmp_path / "sig" / "summary.json").read_text())
    assert out.result.ended == "interrupted" and s["ended"] == "interrupted" and s["verdict"] == "FAIL"
    assert s["steps"] == 8  # steps 0..7
    with open(tmp_path / "sig" / "run.mcap", "rb") as f:
        summary = make_reader(f).get_summary()
    counts = {summary.channels[k].topic: v for k, v in summary.statistics.channel_message_counts.items()}
    assert counts["/mjspace/state"] == 8
