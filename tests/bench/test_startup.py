"""The bench's start-up figures: both ways of starting a run are real `mjspace run` processes that
complete (a failing one raises, naming its command). No timing is asserted (speed goals live in
`mjspace bench`)."""

import math
import os

import pytest

from mjspace.bench.startup import _run, startup_times


@pytest.mark.slow
def test_startup_times_runs_both_ways():
    r = startup_times(repeats=1)
    assert r["startup_runs"] == 1
    for key in ("startup_s", "startup_grasp_solved_s"):
        assert math.isfinite(r[key]) and r[key] > 0
    assert r["startup_grasp_kept_ratio"] == r["startup_grasp_solved_s"] / r["startup_s"]


def test_a_start_that_fails_says_so(tmp_path):
    blocker = tmp_path / "a file"
    blocker.write_text("")
    with pytest.raises(RuntimeError, match="exited 2"):
        _run(blocker / "run", dict(os.environ))  # --out under a file: the CLI's exit 2
