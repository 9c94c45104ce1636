"""`mjspace paper`: the tables are functions of the summaries, failed runs are reported, and the
report is produced end to end (short runs)."""

from __future__ import annotations

import copy
import json

import claim_cases
import numpy as np
import pytest

from mjspace.paper import report
from mjspace.paper.figures import FIGURES
from mjspace.paper.experiments import READINGS, RunSpec, plan, run_spec
from mjspace.paper.claims import claims_table
from mjspace.paper.settings_tables import (
    both_settings_table,
    divergence,
    search_table,
    sensitivity_table,
    setting_changes,
)
from mjspace.paper.tables import ablation_table, markdown_table, runs_table

# synthetic summaries: claim_cases.py (beside this file)
_summary, _paper_like = claim_cases.summary, claim_cases.paper_like


def _row(rows, rid):
    return next(r for r in rows if r["id"] == rid)


def test_claims_table_agrees_with_paper_like_summaries():
    rows = claims_table(_paper_like())
    for rid in ("self_motion", "alpha", "rates_circle", "rates_sine", "manip_circle", "manip_sine", "track"):
        assert _row(rows, rid)["agree"] == "yes", _row(rows, rid)
    assert "+76.76 %" in _row(rows, "self_motion")["ours"]
    assert _row(rows, "fig3")["agree"] == "undecided"  # no sweep given


def test_claims_table_changes_with_the_summaries():
    a = _paper_like()
    b = copy.deepcopy(a)
    b["baseline-circle-qp"]["manipulability"]["ms"]["mean"] = 2.0 * 0.9  # QP now below pi and gp
    b["baseline-self_motion-qp"]["manipulability"]["mw"]["final_over_initial"] = 1.05
    b["baseline-sine-qp"]["joint_rates"].update(max_commanded=0.7, commanded_limit_violations=5)
    ra, rb = claims_table(a), claims_table(b)
    assert ra != rb
    assert _row(rb, "manip_circle")["agree"] == "no"
    assert "0.9000" in _row(rb, "manip_circle")["ours"] and "1.1000" in _row(ra, "manip_circle")["ours"]
    assert _row(rb, "self_motion")["agree"] == "partly" and "+5.00 %" in _row(rb, "self_motion")["ours"]
    assert _row(rb, "rates_sine")["agree"] == "no"
    # pi within the limit: the QP cannot be shown to do better there
    c = copy.deepcopy(a)
    c["baseline-circle-pi"]["joint_rates"]["max_commanded"] = 0.4
    assert _row(claims_table(c), "rates_circle")["agree"] == "partly"


def test_failed_and_missing_runs_are_reported_not_hidden():
    s = _paper_like()
    s["baseline-sine-gp"] = _summary("sine", "gp", ended="fault", valid=False, reason="weld torn", err=0.2)
    del s["baseline-self_motion-qp"]
    rows = claims_table(s)
    assert _row(rows, "self_motion")["agree"] == "undecided"
    assert "not run" in _row(rows, "self_motion")["why"]
    track = _row(rows, "track")
    assert track["agree"] == "partly" and "weld torn" in track["why"] and "fault" in track["why"]
    assert "(runs FAIL)" in _row(rows, "manip_sine")["agree"]
    rt = {r["run"]: r for r in runs_table(s)}
    assert rt["baseline-sine-gp"]["verdict"] == "FAIL: weld torn"
    assert rt["baseline-sine-gp"]["ended"].startswith("fault")
    s["baseline-circle-qp"]["validation"] = {"passed": False, "checks": [
        {"name": "weld violation, position", "value": 1e-3, "budget": 1e-6, "passed": False}]}
    assert "FAIL: weld violation" in {r["run"]: r for r in runs_table(s)}["baseline-circle-qp"]["validation"]


def test_a_verdict_summary_reads_like_a_valid_one():
    """summary.json now carries "verdict"/"failed"; the report reads them as it read "valid"/"invalid_reason"."""
    old = _paper_like()
    new = _paper_like()
    old["baseline-sine-gp"] = _summary("sine", "gp", ended="fault", valid=False, reason="weld torn", err=0.2)
    new["baseline-sine-gp"] = {k: v for k, v in old["baseline-sine-gp"].items() if k not in ("valid", "invalid_reason")}
    new["baseline-sine-gp"].update(verdict="FAIL", failed=["weld torn"])
    for k in new:
        if k != "baseline-sine-gp":
            new[k] = {kk: vv for kk, vv in new[k].items() if kk not in ("valid", "invalid_reason")}
            new[k].update(verdict="PASS", failed=[])
    assert claims_table(new) == claims_table(old)
    assert runs_table(new) == runs_table(old)


def test_runs_that_stopped_early_are_compared_over_the_common_window():
    s = _paper_like()
    s["baseline-circle-qp"].update(ended="fault", verdict="FAIL", failed=["weld torn"],
                                   stopped_at={"step": 100, "time": 1.0, "cause": "weld torn"})
    t_long, t_short = np.linspace(0, 10, 1001), np.linspace(0, 1, 101)
    traces = {"baseline-circle-pi": {"time": t_long, "ms": np.where(t_long <= 1, 2.0, 0.2)},
              "baseline-circle-gp": {"time": t_long, "ms": np.where(t_long <= 1, 2.0, 0.2)},
              "baseline-circle-qp": {"time": t_short, "ms": np.full(101, 1.8)}}
    # Over each run's own length the QP (0.9 of its start) beats pi and gp (dragged down after t = 1 s);
    # over the first second, which all three cover, it does not.
    s["baseline-circle-qp"]["manipulability"]["ms"].update(mean=1.8, initial=2.0)
    s["baseline-circle-pi"]["manipulability"]["ms"].update(mean=0.36, initial=2.0)
    s["baseline-circle-gp"]["manipulability"]["ms"].update(mean=0.36, initial=2.0)
    assert _row(claims_table(s), "manip_circle")["agree"].startswith("yes")
    row = _row(claims_table(s, traces=traces), "manip_circle")
    assert row["agree"].startswith("no") and "over the first 1.00 s" in row["ours"]


def test_fig3_claim_uses_the_sweep():
    x = np.linspace(1.5, 4.1, 50)
    m = np.sin(np.pi * (x - 1.4) / 2.7).clip(0)
    sweep = {"ok": True, "data": {"continuation": {"x": x.tolist(), "mw": m.tolist(), "ms": m.tolist()},
                                  "min_norm": {"x": x.tolist(), "mw": m.tolist(), "ms": m.tolist()},
                                  "reach_limit": {"last_reachable": 4.1}}}
    assert _row(claims_table({}, sweep=sweep), "fig3")["agree"] == "yes"
    flat = copy.deepcopy(sweep)
    flat["data"]["continuation"]["mw"] = np.ones_like(x).tolist()
    assert _row(claims_table({}, sweep=flat), "fig3")["agree"] == "no"


def test_ablation_table_has_every_reading_and_follows_the_summaries():
    s = _paper_like()
    for r in READINGS[1:]:
        for k, v in list(s.items()):
            if k.startswith("baseline-") and "alpha" not in k and "-gp" not in k:
                s[k.replace("baseline-", r.name + "-", 1)] = copy.deepcopy(v)
    extras = {"no-target-circle-qp": {"base_twist_err_controller_model": 0.8, "base_twist_err_judge": 1e-4}}
    rows = ablation_table(s, extras)
    assert all(set(r) == {"claim"} | {x.name for x in READINGS} for r in rows)
    gain = next(r for r in rows if r["claim"].startswith("self-motion"))
    assert gain["no-target"] == "+76.76 %"
    s2 = copy.deepcopy(s)
    s2["no-target-self_motion-qp"]["manipulability"]["mw"]["final_over_initial"] = 1.2
    gain2 = next(r for r in ablation_table(s2, extras) if r["claim"].startswith("self-motion"))
    assert gain2["no-target"] == "+20.00 %" and gain2["baseline"] == "+76.76 %"
    bt = next(r for r in rows if r["claim"].startswith("base twist: controller"))
    assert bt["no-target"].startswith("max 0.8") and bt["baseline"] == "n/a"
    assert markdown_table(rows).count("\n") == len(rows) + 2


def test_plan_covers_the_paper_and_the_ablation():
    full, quick = plan(), plan(quick=True)
    keys = [s.key for s in full]
    assert len(keys) == len(set(keys))
    for k in ("baseline-self_motion-qp", "baseline-circle-pi", "baseline-circle-gp", "baseline-circle-qp",
              "baseline-sine-pi", "baseline-sine-gp", "baseline-sine-qp", "baseline-circle-qp-alpha=0",
              "no-target-circle-qp", "second-grasp-sine-pi", "base-frame-self_motion-qp"):
        assert k in keys
    assert len([s for s in quick if s.group == "alpha"]) < len([s for s in full if s.group == "alpha"])
    d = {s.key: s.override_dict() for s in full}
    assert d["baseline-sine-qp"]["trajectory.duration"] == 12.0
    assert d["no-target-circle-pi"]["model.include_target"] is False
    assert all(s.override_dict()["trajectory.duration"] == 0.5 for s in plan(quick=True, duration_scale=0.25)
               if s.group != "search")
    # the paper's runs again on the kinematic plant, the sensitivity settings and the 76.76 % search
    assert d["kinematic-circle-pi"]["plant.kind"] == "kinematic" and "kinematic-circle-qp-alpha=0" in d
    assert d["kinematic-sine-qp"]["controller.control_period"] == 0.002
    assert d["sens-servo-5ms-sine-qp"]["plant.servo_time_constant"] == 0.005
    assert d["sens-servo-5ms-sine-qp"]["plant.timestep"] == 2.5e-4
    assert "sens-rate-1-circle-pi" not in d and d["sens-rate-1-circle-gp"]["controller.rate_limit"] == 1.0
    search = [k for k in keys if k.startswith("search-")]
    assert len(search) == 16 + 5 * 3  # every combination of the 4 readings; 3 more gradients on the singles
    sm = d["search-no-target+position-only-log30"]
    assert sm["model.include_target"] is False and sm["trajectory.pose"] == "position"
    assert sm["plant.kind"] == "kinematic" and sm["trajectory.duration"] == 20.0
    assert next(s for s in full if s.key == "search-second-grasp-log30").grasp == "second"
    assert not [s for s in plan(groups=()) if s.group in ("kinematic", "sensitivity", "search")]


def _with_kinematic(s: dict, **changes) -> dict:
    """The paper-like summaries again under the "kinematic" reading, with `changes` (key -> ms_mean)."""
    out = dict(s)
    for k, v in s.items():
        out["kinematic-" + k[len("baseline-"):]] = copy.deepcopy(v)
    for k, ms in changes.items():
        out[k]["manipulability"]["ms"]["mean"] = 2.0 * ms
    return out


def _trace(ms, sigma=1.0):
    t = np.linspace(0.0, 1.0, len(ms))
    return {"time": t, "ms": np.asarray(ms, float), "mw": np.ones(len(ms)), "sigma_min": np.full(len(ms), sigma)}


def test_both_settings_table_gives_each_setting_its_own_verdict():
    s = _with_kinematic(_paper_like(), **{"kinematic-circle-qp": 0.97})  # kinematic: QP no longer above gp
    both = both_settings_table(claims_table(s), claims_table(s, reading="kinematic"))
    row = _row(both, "manip_circle")
    assert row["agree"] == "yes" and row["agree (kinematic)"] == "partly"
    assert "qp 1.1000" in row["closed loop"] and "qp 0.9700" in row["kinematic"]
    assert _row(both, "manip_sine")["agree (kinematic)"] == "yes"
    changes = setting_changes(both, s, {})
    # the circle/qp run at alpha 35 is also Fig. 5's reference, so the alpha claim moves with it
    assert [c["claim"] for c in changes] == [_row(both, "alpha")["claim"], row["claim"]]
    assert all("circle/qp" in c["what differs"] for c in changes)


def test_divergence_and_the_near_singularity_are_measured_from_the_traces():
    a = _trace([1.0] * 6 + [0.8] * 5, sigma=0.5)
    a["sigma_min"][5] = 0.007
    b = _trace([1.0] * 8 + [0.9] * 3)
    assert divergence(a, b, "ms") == pytest.approx(0.6)
    assert divergence(a, a, "ms") is None
    s = _with_kinematic(_paper_like(), **{"kinematic-circle-pi": 1.2})
    both = both_settings_table(claims_table(s), claims_table(s, reading="kinematic"))
    traces = {"baseline-circle-pi": a, "kinematic-circle-pi": b}
    text = next(c for c in setting_changes(both, s, traces) if "circle" in c["claim"])["what differs"]
    assert "until t = 0.60 s" in text and "sigma_min(J) = 0.007" in text and "near-singular" in text


def test_sensitivity_table_ranks_each_setting():
    s = _with_kinematic(_paper_like())
    for sv in ("servo-5ms", "servo-20ms"):
        for m, v in (("pi", 1.2), ("gp", 1.0), ("qp", 1.1)):
            s[f"sens-{sv}-circle-{m}"] = report_summary("circle", m, v)
    rows = sensitivity_table(s)
    circle = {r["setting"]: r for r in rows if r["scenario"] == "circle"}
    assert circle["10 ms servos, 0.5 rad/s (the default)"]["ranking"] == "qp > gp > pi"
    assert circle["5 ms servos (RK4 step 0.25 ms)"]["ranking"] == "pi > qp > gp (differs)"
    assert circle["kinematic plant (ideal servos, 2 ms control period)"]["ranking"] == "qp > gp > pi (as default)"
    assert circle["20 ms servos"]["QP - pi"] == "-0.1000"
    assert "rate limit 1.0 rad/s" not in circle  # not run: no row


def report_summary(sc, m, ms_mean):
    return _summary(sc, m, ms_mean=ms_mean)


def test_search_table_finds_the_closest_reading():
    s, ex = {}, {}
    for key, gains, trend in (("search-baseline-log30", (1.06, 1.10, 1.16, 1.16), 0.0),
                              ("search-no-target+base-frame-log30", (1.07, 1.36, 1.78, 2.5), 0.05),
                              ("search-position-only-log30", (2.0, 4.0, 4.5, 4.55), 0.0)):
        s[key] = _summary("self_motion", "qp", mw_final=gains[-1])
        s[key]["sim_time"] = 20.0
        ex[key] = {"index_at": dict(zip(("2", "5", "10", "20"), gains)), "index_trend_end_per_s": trend}
    rows, closest = search_table(s, ex)
    assert len(rows) == 3 and rows[1]["readings"] == "no-target + base-frame"
    assert rows[1]["gain at 10 s"] == "+78.0 %" and rows[1]["gain at the end"] == "+150.0 %"
    c = closest["at_10s"]
    assert c["run"] == "search-no-target+base-frame-log30" and c["within_10pct"]
    assert closest["converged"]["run"] == "search-baseline-log30" and not closest["converged"]["within_10pct"]


def test_run_spec_reports_a_fault_and_an_exception(tmp_path):
    # A weld tear bound no weld can meet: the run stops at once on a fault.
    torn = run_spec(RunSpec("torn", "circle", (("trajectory.duration", 0.05), ("controller.method", "pi"),
                                               ("plant.weld_tear_pos", 1e-15))), tmp_path)
    assert torn["summary"]["ended"] == "fault" and torn["summary"]["verdict"] == "FAIL"
    assert any("weld" in f for f in torn["summary"]["failed"])
    bad = run_spec(RunSpec("bad", "circle", (("controller.method", "nope"),)), tmp_path)
    assert bad["summary"]["ended"] == "error" and bad["error"]
    settings = {"quick": True, "jobs": 1, "wall_s": 1.0, "durations": {}, "alphas": [], "argv": []}
    path = report.write_report(tmp_path, {"torn": torn, "bad": bad}, None, settings)
    text = path.read_text()
    assert "2 run(s) FAIL" in text and "`torn` fault" in text and "raised an exception" in text
    assert not [w for w in ("invalid", "validly", "| valid |") if w in text]  # one verdict word: PASS or FAIL
    assert "| verdict |" in text and "| FAIL: " in text
    assert (tmp_path / "figures" / "fig6_circle.png").exists()


def test_progress_lines_say_PASS_or_FAIL_with_the_cause(tmp_path):
    """`mjspace paper`'s line per run uses the verdict word of `mjspace run`; only a FAIL carries a cause."""
    from mjspace.paper.experiments import run_all

    short = (("trajectory.duration", 0.05), ("controller.method", "pi"))
    specs = [RunSpec("held", "circle", short), RunSpec("torn", "circle", (*short, ("plant.weld_tear_pos", 1e-15)))]
    lines: list[str] = []
    records, _, interrupted = run_all(specs, tmp_path, jobs=1, sweep=False, log=lines.append)
    assert not interrupted and len(lines) == 2
    line = {ln.split()[0]: ln for ln in lines}
    assert line["held"].split()[1:3] == ["completed", "PASS"] and "(" not in line["held"]
    assert line["torn"].split()[1:3] == ["fault", "FAIL"] and "weld" in line["torn"]
    assert records["held"]["summary"]["verdict"] == "PASS"


def test_main_rejects_bad_usage(capsys):
    assert report.main(["--jobs", "0"]) == 2
    assert report.main(["--frobnicate"]) == 2
    assert "error" in capsys.readouterr().err


@pytest.mark.slow
def test_reproduce_end_to_end(tmp_path):
    """The whole pipeline on very short runs (0.2 s each), three readings, two alphas."""
    out = tmp_path / "paper"
    path = report.reproduce(out, quick=True, jobs=2, duration_scale=0.1, alphas=(0.0, 35.0),
                            readings=(READINGS[0], READINGS[1], READINGS[4]), groups=("kinematic",))
    assert path == out / "report.md" and path.exists()
    rep = json.loads((out / "report.json").read_text())
    assert not rep["exceptions"], rep["exceptions"]
    for name, (fname, _) in FIGURES.items():
        assert (out / "figures" / fname).stat().st_size > 1000, name
    text = path.read_text()
    for needle in ("## The paper's claims", "## Ablation", "## Every run", "Wall time of the whole reproduction",
                   "76.76", "figures/fig3_stretch.png"):
        assert needle in text
    assert len(rep["claims"]) == 8 and rep["settings"]["wall_s"] > 0
    # every claim in both settings, the kinematic runs on the kinematic plant
    assert len(rep["claims_both"]) == 8 and "agree (kinematic)" in text
    assert all(r["kinematic"] != "not run" for r in rep["claims_both"])
    kin = json.loads((out / "runs" / "kinematic-circle-pi" / "summary.json").read_text())
    assert kin["plant"]["kind"] == "kinematic" and kin["validation"]["passed"]
    assert rep["sweep"]["reach_limit"]["last_reachable"] > 3.0
    # the controller's own model without the target mispredicts the base twist; with it, it does not
    ex = {r["run"]: r for r in rep["runs"]}
    no_t = float(ex["no-target-circle-qp"]["base twist err (judge / controller model)"].split(" / ")[1])
    base = float(ex["baseline-circle-qp"]["base twist err (judge / controller model)"].split(" / ")[1])
    assert no_t > 0.05 and base < 0.01
    (out / "report.md").unlink()
    assert report.rerender(out) == path and "## The paper's claims" in path.read_text()
    assert json.loads((out / "report.json").read_text())["claims"] == rep["claims"]
    sec = report.readme_section(out, repo_root=tmp_path)
    assert "(paper/figures/fig6_circle.png)" in sec and "| claim |" in sec
