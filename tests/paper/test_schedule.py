"""The order a reproduction's runs go to the pool in: the expected wall times from the scenarios."""

from __future__ import annotations

from mjspace.paper.experiments import _scenario_of, plan
from mjspace.paper.schedule import expected_wall_s


def test_the_long_runs_go_first():
    """The measured order of the full mode's costs (README "Throughput"): the collision runs (15 to 21 s),
    the kinematic runs at 2 ms control (9 to 11 s), the search (4 to 5 s), then the closed loop (2 to 3 s)."""
    cost = {s.key: expected_wall_s(_scenario_of(s)) for s in plan()}
    collision = [k for k in cost if k.endswith("-with") and ("clearance" in k or "obstacle" in k)]
    kinematic = [k for k in cost if k.startswith("kinematic-")]
    search = [k for k in cost if k.startswith("search-")]
    closed = [k for k in cost if k.startswith(("baseline-", "no-target-", "base-frame-", "sens-rate"))]
    assert len(collision) == 3 and len(kinematic) == 11 and len(search) == 31 and closed
    assert min(cost[k] for k in collision) > max(cost[k] for k in kinematic)
    assert min(cost[k] for k in kinematic) > max(cost[k] for k in search)
    assert min(cost[k] for k in search) > max(cost[k] for k in closed)
    # half the RK4 step doubles the physics: the 5 ms-servo runs cost more than their default runs
    assert cost["sens-servo-5ms-circle-qp"] > cost["baseline-circle-qp"]
    for k in ("baseline-circle-qp", "kinematic-circle-qp", "ext-circle_clearance-with"):
        assert 1.0 < cost[k] < 30.0, (k, cost[k])  # seconds, not milliseconds or minutes
