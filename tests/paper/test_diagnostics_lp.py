"""The paper's feasibility diagnostic (r* at every tenth state) on a real run: DAQP against HiGHS."""

from __future__ import annotations

import numpy as np
import pytest

from mjspace.model import feasibility
from mjspace.paper.diagnostics import min_max_rate
from mjspace.scenario.toml_io import load_scenario, with_overrides
from mjspace.sim.runner import execute


@pytest.mark.slow
@pytest.mark.parametrize("name, method", [("circle", "pi"), ("self_motion", "qp")])
def test_r_star_along_a_run_is_highs_answer(tmp_path, monkeypatch, name, method):
    """The circle with the pseudoinverse passes the right elbow's singularity (t = 6.2 to 6.5 s,
    r* up to 80 rad/s); the self-motion's r* is small (1e-4 rad/s: the target held), where DAQP
    at its default constraint tolerance (1e-6) came out up to 0.16 % low. Measured over the 101
    sampled states of each: 8.2e-10 relative at worst (circle), where HiGHS meets the equality to
    2.2e-9 and DAQP to 2e-15; budget 1e-8."""
    sc = with_overrides(load_scenario(name), **{"controller.method": method})
    out = execute(sc, tmp_path / "run", mcap=False, rerun=False)
    rows = out.result.trace.rows
    t, daqp_r = min_max_rate(out.sim, rows)
    monkeypatch.setattr(feasibility, "_daqp_lp", lambda J, rhs: None)  # every LP to HiGHS
    t2, highs_r = min_max_rate(out.sim, rows)
    assert np.array_equal(t, t2) and len(t) == 101
    assert not np.isnan(daqp_r).any() and not np.isnan(highs_r).any()
    if name == "circle":
        assert daqp_r.max() > 10 * sc.controller.rate_limit  # the singularity is among the states
    np.testing.assert_allclose(daqp_r, highs_r, rtol=1e-8, atol=0)
