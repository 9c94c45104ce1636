"""Long runs: the logs keep every N-th step (--log-every), the trace and timeseries.npz keep all."""

from __future__ import annotations

import numpy as np
import pytest
from mcap.reader import make_reader

from mjspace.cli import main
from mjspace.scenario.toml_io import load_scenario, with_overrides
from mjspace.sim.runner import execute


def test_log_every_decimates_the_logs_only(tmp_path):
    sc = with_overrides(load_scenario("circle"), **{"trajectory.duration": 0.23})  # steps 0..23
    out = execute(sc, tmp_path / "run", mcap=True, rerun=False, log_every=5)
    with open(tmp_path / "run" / "run.mcap", "rb") as f:
        stats = make_reader(f).get_summary().statistics
    per_step = max(stats.channel_message_counts.values())  # the per-step channels
    assert per_step == 6  # steps 0, 5, 10, 15, 20 and the last one, 23
    z = np.load(tmp_path / "run" / "timeseries.npz")
    assert len(z["time"]) == 24 and out.summary["steps"] == 24
    assert out.summary["plant"]["log_every"] == 5


@pytest.mark.parametrize("value", ["0", "-3", "two"])
def test_log_every_must_be_a_positive_count(value, capsys):
    assert main(["run", "circle", "--log-every", value]) == 2
    err = capsys.readouterr().err
    assert "whole number of control steps >= 1" in err and "Traceback" not in err
