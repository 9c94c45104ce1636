"""The claims as data: each claim is a function with its rule in its docstring, and the tables
they make are the tables the report made before (recorded with commit 813855b on the inputs
of claim_cases.py: paper-like, changed, failed and missing, early-stopped, our own shape,
and the committed Fig. 3 sweep)."""

from __future__ import annotations

import json
from pathlib import Path

import claim_cases
import pytest

from mjspace.paper import claims
from mjspace.paper.claims import CLAIMS, RULES, claims_table, rule_of
from mjspace.paper.tables import ablation_table, runs_table

DATA = Path(__file__).resolve().parent / "data"
GOLDEN = json.loads((DATA / "claims_golden.json").read_text())
CASES = claim_cases.cases(DATA)


def _jsonable(rows):
    return json.loads(json.dumps(rows))  # the golden file went through JSON too


@pytest.mark.parametrize("name", sorted(GOLDEN["claims"]))
def test_claims_table_is_unchanged(name):
    s, ex, sw, tr = CASES["claims"][name]
    assert _jsonable(claims_table(s, ex, sweep=sw, traces=tr)) == GOLDEN["claims"][name]


@pytest.mark.parametrize("name", sorted(GOLDEN["ablation"]))
def test_ablation_and_runs_tables_are_unchanged(name):
    s, ex = CASES["tables"][name]
    assert _jsonable(ablation_table(s, ex)) == GOLDEN["ablation"][name]
    assert _jsonable(runs_table(s, ex)) == GOLDEN["runs"][name]


def test_every_claim_states_its_rule_with_the_numbers_it_uses():
    assert len({c(claims.Evidence({})).id for c in CLAIMS}) == len(CLAIMS) == 8
    assert f"<= {claims.SINGULAR_TOL:.0%} of their maximum" in RULES["fig3"]
    assert f"within a factor {claims.GAIN_FACTOR:g} of +76.76 %" in RULES["self_motion"]
    assert f"by <= {claims.ALPHA_SPREAD:.0%} (of alpha = 35's)" in RULES["alpha"]
    assert f"<= {claims.TRACK_TOL * 100:g} cm" in RULES["track"]
    assert "beyond 0.5 rad/s" in RULES["rates"] and claims.RATE_LIMIT == 0.5
    for c in CLAIMS:
        assert rule_of(c.fn) and "\n" not in rule_of(c.fn)


def test_a_verdict_carries_its_numbers():
    s, ex, sw, _ = CASES["claims"]["ours_like"]
    ev = claims.Evidence(s, ex, sw)
    v = claims.self_motion_gain(ev)
    assert v.agree == "partly" and v.numbers["gain"] == pytest.approx(0.1591)
    r = claims.joint_rates(ev, "circle", "Fig. 7")
    assert r.numbers["relaxed_steps"] == 803 and r.numbers["max_commanded"]["qp"] == 0.5
