"""The report's Extensions table (mjspace.paper.extensions) from real, short runs of issue 15's
scenarios with and without their pieces: every number read back from the runs' summaries."""

from __future__ import annotations

import pytest

from mjspace.paper.experiments import plan, run_spec
from mjspace.paper.extensions import EXTENSIONS, extension_specs, extensions_section, extensions_table


def test_plan_has_each_extension_with_and_without_its_piece():
    specs = {s.key: s for s in plan(quick=True) if s.group == "extensions"}
    assert set(specs) == {f"ext-{n}-{w}" for n in EXTENSIONS for w in ("with", "without")}
    assert specs["ext-circle_clearance-without"].override_dict()["controller.pieces"] == ()
    assert "controller.pieces" not in specs["ext-circle_clearance-with"].override_dict()


@pytest.fixture(scope="module")
def summaries(tmp_path_factory):
    root = tmp_path_factory.mktemp("ext")
    recs = [run_spec(s, root) for s in extension_specs(quick=True, duration_scale=0.1)]  # 0.2 s each
    assert not [r["error"] for r in recs if r["error"]]
    return {r["key"]: r["summary"] for r in recs}


def test_table_reads_the_summaries(summaries):
    rows = {(r["scenario"], r["piece"]): r for r in extensions_table(summaries)}
    assert len(rows) == 2 * len(EXTENSIONS) == 10
    for name, (piece, _keeps) in EXTENSIONS.items():
        s = summaries[f"ext-{name}-with"]
        r = rows[(name, piece)]
        assert r["verdict"] == s["verdict"] == "PASS"
        assert r["base_rotation_max_rad"] == s["base_attitude"]["rotation_max_rad"]
        assert r["min_clearance_m"] == s["clearance"]["min_m"] and r["min_clearance_pair"] == s["clearance"]["min_pair"]
        assert r["min_joint_margin_rad"] == s["joint_ranges"]["min_margin_rad"]
        assert r["index_mean_over_initial"] == s["manipulability"]["mean"] / s["manipulability"]["initial"]
        assert (name, "(none)") in rows
    text = "\n".join(extensions_section(summaries))
    assert text.startswith("## Extensions") and text.count("| circle_clearance |") == 2
    assert extensions_section({}) == []
