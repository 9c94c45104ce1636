"""One verdict a script can read: `run`, `validate` and `model` never pass what failed.

Real runs, real logs read back by their readers; tampering done with the MCAP and numpy
writers (tests/_logs.py).
"""

from __future__ import annotations

import dataclasses

import json
import os
import shutil
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from _logs import edit_mcap, edit_npz, truncate
from mjspace.sim.trace import Trace
from mjspace.cli.commands import _exit_code, main
from mjspace.sim.logread import read_mcap
from mjspace.sim.mjcf import MJCF_DIR, ROBOT_FILE
from mjspace.sim.replay import validate_run
from mjspace.sim.summary import build_summary
from mjspace.testing import push_base, run_scenario

MJSPACE = [sys.executable, "-m", "mjspace.cli"]
JOINT = 7 + 3  # qpos index of the left arm's joint 4 (after the base's free joint)


@pytest.fixture(scope="module")
def clean_run(tmp_path_factory):
    """A short circle with both timeseries.npz and run.mcap."""
    out = tmp_path_factory.mktemp("clean") / "run"
    return run_scenario("circle", out, duration=0.5, overrides={}, logs=True)


@pytest.fixture
def run_copy(clean_run, tmp_path):
    dst = tmp_path / "run"
    shutil.copytree(clean_run.out_dir, dst)
    return dst


def _validate(path, capsys) -> tuple[int, str, str]:
    code = main(["validate", str(path)])
    out, err = capsys.readouterr()
    assert "Traceback" not in err
    return code, out, err


# ------------------------------------------------------------------ run: the three failing cases

def test_clean_run_passes_from_both_logs(run_copy, capsys):
    r = validate_run(run_copy)
    assert r.verdict == "PASS", r.failed
    assert [s.name for s in r.sources] == ["timeseries.npz", "run.mcap"]
    assert all(s.steps == 51 and not s.tampered for s in r.sources)
    code, out, _ = _validate(run_copy, capsys)
    assert code == 0 and "verdict: PASS" in out


def test_run_without_the_target_in_the_controller_model_exits_1(tmp_path, capsys):
    code = main(["run", "circle", "--duration", "1", "--set", "model.include_target=false", "--out",
                 str(tmp_path / "nt"), "--no-mcap", "--no-rerun", "--quiet"])
    out = capsys.readouterr().out
    assert code == 1
    lines = out.splitlines()
    assert lines[0] == "ended: completed" and lines[1] == "verdict: FAIL"
    assert "controller model's predicted base twist" in out
    s = json.loads((tmp_path / "nt" / "summary.json").read_text())
    assert s["verdict"] == "FAIL" and "valid" not in s


def test_run_whose_base_was_pushed_exits_1(tmp_path):
    """1e-3 N for 30 ms on the base: |P| = 3e-5 kg m/s."""
    out = run_scenario("circle", tmp_path / "pushed", duration=0.5, setup=push_base([1e-3, 0, 0, 0, 0, 0], 0.1, 0.03))
    s = out.summary
    assert s["ended"] == "completed" and s["verdict"] == "FAIL"
    assert any("linear momentum" in f for f in s["failed"])
    assert s["momentum"]["max_abs_P"] == pytest.approx(3e-5, rel=0.02)
    assert _exit_code(s["ended"], s["verdict"]) == 1


@pytest.fixture
def t50(tmp_path) -> Path:
    """The packaged robot MJCF with a 50 kg target."""
    text = (MJCF_DIR / ROBOT_FILE).read_text()
    i = text.index('<body name="target"')
    j = text.index('mass="100"', i)
    f = tmp_path / "t50.xml"
    f.write_text(text[:j] + 'mass="50"' + text[j + len('mass="100"'):])
    return f


def test_run_on_an_mjcf_with_a_50kg_target_exits_2_naming_the_mass(t50, tmp_path, capsys):
    code = main(["run", "circle", "--model", str(t50), "--out", str(tmp_path / "x"), "--quiet"])
    err = capsys.readouterr().err
    assert code == 2 and "Traceback" not in err
    assert "mass [kg] of 'target': MJCF 50, analytical model 100" in err
    assert not (tmp_path / "x").exists()  # nothing is written


def test_model_command_compares_the_same_list(t50, capsys):
    assert main(["model", "--model", str(t50)]) == 1
    out = capsys.readouterr().out
    assert "MISMATCH mass [kg] of 'target': MJCF 50, analytical model 100" in out and "verdict: DISAGREE" in out
    assert main(["model"]) == 0
    out = capsys.readouterr().out
    assert "0 mismatch(es)" in out and "verdict: agree" in out


@pytest.mark.parametrize("edit, needle", [
    (lambda t: t.replace('<weld name="left/grasp" site1="left/ee"', '<weld name="left/grasp" site1="right/ee"'),
     "weld (type, object type, sites (by id), active) of 'left/grasp'"),
    (lambda t: t.replace('gravity="0 0 0"', 'gravity="0 0 -9.81"'), "gravity"),
    (lambda t: t.replace('diaginertia="0.0047 0.0064 0.0047"', 'diaginertia="0.0047 0.0047 0.0064"', 1),
     "inertia [kg m^2] (inertial frame) of 'left/link3'"),
    (lambda t: t.replace('<inertial pos="0 -0.725 0" mass="8"', '<inertial pos="0 -0.7 0" mass="8"', 1),
     "centre of mass [m] of 'left/link2'"),
])
def test_every_listed_quantity_is_compared(edit, needle, tmp_path, capsys):
    text = (MJCF_DIR / ROBOT_FILE).read_text()
    edited = edit(text)
    assert edited != text
    f = tmp_path / "edited.xml"
    f.write_text(edited)
    assert main(["model", "--model", str(f)]) == 1
    assert needle in capsys.readouterr().out


def test_a_torn_weld_is_fail_even_when_the_run_completed(clean_run):
    """The summary names the tear itself, beside the weld check (a verdict without `not torn` fails here)."""
    res, sim = clean_run.result, clean_run.sim
    cols = {k: res.trace.array(k) for k in res.trace.columns()}
    cols["weld_err_pos"][-1] = 2 * res.scenario.plant.weld_tear_pos
    torn = Trace()  # the same rows with the last weld violation beyond the tear bound
    for i in range(len(res.trace)):
        torn.add(**{k: v[i] for k, v in cols.items()})
    s = build_summary(dataclasses.replace(res, trace=torn), sim, {})
    assert s["ended"] == "completed" and s["verdict"] == "FAIL" and "welds torn" in s["failed"]


# ------------------------------------------------------------------ validate: from the log, not from stored verdicts

def test_edited_qpos_in_the_npz_fails(run_copy, capsys):
    edit_npz(run_copy / "timeseries.npz", lambda r: r["qpos"].__setitem__((20, JOINT), r["qpos"][20, JOINT] + 1e-3))
    code, out, _ = _validate(run_copy, capsys)
    assert code == 1 and "verdict: FAIL" in out
    assert "timeseries.npz and run.mcap log different qpos at step 20" in out
    assert "timeseries.npz: stored weld_err_pos differs from the one recomputed" in out


def test_edited_qpos_in_the_mcap_fails(run_copy, capsys):
    def edit(d):
        if d["step"] == 20:
            d["qpos"][JOINT] += 1e-3

    edit_mcap(run_copy / "run.mcap", "/mjspace/state", edit)
    code, out, _ = _validate(run_copy, capsys)
    assert code == 1
    assert "log different qpos at step 20" in out and "run.mcap: stored weld_err_pos differs" in out


def test_doubled_joint_rates_and_a_shifted_base_fail_in_an_npz_alone(run_copy, capsys):
    """The issue's edit, on a folder without its MCAP: the replay itself shows it."""
    (run_copy / "run.mcap").unlink()
    (run_copy / "run.rrd").unlink(missing_ok=True)

    def edit(r):
        r["qvel"][:, 6:20] *= 2.0  # the joint rates (after the base's 6 dofs)
        r["qpos"][:, 0] += 1.0  # the base 1 m along x

    edit_npz(run_copy / "timeseries.npz", edit)
    r = validate_run(run_copy)
    assert r.verdict == "FAIL"
    text = "\n".join(r.failed)
    assert "weld violation, position" in text and "stored momentum_plant differs" in text


def test_an_edited_stored_figure_fails(run_copy, capsys):
    edit_npz(run_copy / "timeseries.npz", lambda r: r["momentum_plant"].__setitem__((5, 0), 0.0 + 1e-12))
    code, out, _ = _validate(run_copy, capsys)
    assert code == 1 and "timeseries.npz: stored momentum_plant differs from the one recomputed" in out
    assert "at step 5" in out


def test_an_edited_summary_fails(run_copy, capsys):
    f = run_copy / "summary.json"
    s = json.loads(f.read_text())
    s["validation"]["checks"][0]["value"] = 0.0
    f.write_text(json.dumps(s))
    code, out, _ = _validate(run_copy, capsys)
    assert code == 1 and "summary.json: linear momentum |P| (plant) is stored as 0.0" in out


def test_a_deleted_step_fails(run_copy, capsys):
    edit_npz(run_copy / "timeseries.npz", lambda r: [r.__setitem__(k, v[:-1]) for k, v in list(r.items())
                                                       if k not in ("mjcf_xml",) and np.ndim(v) and len(v) == 51])
    (run_copy / "run.mcap").unlink()
    code, out, _ = _validate(run_copy, capsys)
    assert code == 1 and "holds 50 steps of the scenario's 51" in out


@pytest.mark.parametrize("name, damage", [
    ("timeseries.npz", truncate),
    ("timeseries.npz", lambda p: p.write_bytes(b"not a zip file at all")),
    ("run.mcap", truncate),
    ("run.mcap", lambda p: p.write_bytes(b"\x89MCAP0\r\n" + os.urandom(64))),
    ("summary.json", lambda p: p.write_text("{ truncated")),
])
def test_a_corrupt_or_truncated_file_exits_2_naming_it(run_copy, name, damage, capsys):
    damage(run_copy / name)
    code, _out, err = _validate(run_copy, capsys)
    assert code == 2 and str(run_copy / name) in err


def test_a_missing_run_folder_exits_2(tmp_path, capsys):
    code, _out, err = _validate(tmp_path / "nope", capsys)
    assert code == 2 and "no such run folder" in err
    empty = tmp_path / "empty"
    empty.mkdir()
    code, _out, err = _validate(empty, capsys)
    assert code == 2 and "holds neither timeseries.npz nor run.mcap" in err


def test_a_sigkilled_run_is_validated_from_its_mcap(tmp_path, capsys):
    out = tmp_path / "killed"
    proc = subprocess.Popen([*MJSPACE, "run", "circle", "--duration", "5", "--out", str(out), "--no-rerun",
                             "--quiet"], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    deadline = time.time() + 900  # generous: on a loaded 2-core machine the setup alone can take minutes
    try:
        while time.time() < deadline and proc.poll() is None:  # until two chunks (50 steps each) are flushed
            if (out / "run.mcap").exists() and len(read_mcap(out / "run.mcap").steps) >= 100:
                break
            time.sleep(0.5)
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=60)
    assert proc.returncode == -signal.SIGKILL
    assert not (out / "summary.json").exists() and not (out / "timeseries.npz").exists()
    r = validate_run(out)
    (mc,) = r.sources
    assert mc.name == "run.mcap" and not mc.complete and mc.steps >= 100 and mc.steps % 50 == 0
    assert all(c.passed for c in r.checks), r.failed  # what was flushed holds
    assert r.verdict == "FAIL" and r.failed == ["not completed (ended: incomplete)"]
    code, text, _ = _validate(out, capsys)
    assert code == 1 and f"up to t = {mc.t_end:.3f} s" in text


# ------------------------------------------------------------------ the user-facing edges

def test_the_summary_leads_with_the_verdict_and_explains_relaxed_steps(tmp_path, capsys):
    code = main(["run", "circle", "--duration", "0.5", "--rate-limit", "0.2", "--out", str(tmp_path / "r"),
                 "--no-mcap", "--no-rerun", "--quiet"])
    out = capsys.readouterr().out.splitlines()
    s = json.loads((tmp_path / "r" / "summary.json").read_text())
    assert code == 0 and s["solver"]["relaxed_steps"] > 0
    assert out[0] == "ended: completed" and out[1] == "verdict: PASS"
    pct = 100 * s["solver"]["relaxed_steps"] / (s["steps"] - 1)
    assert out[2] == (f"note: the 0.2 rad/s rate limit cannot meet the full-pose task on {pct:.0f} % of the steps "
                      f"({s['solver']['relaxed_steps']} of {s['steps'] - 1} relaxed), so the target was slowed there: "
                      f"max target position error {s['tracking']['position_m']['max'] * 1e3:.4g} mm")
    # --out on a folder holding a run: refused, unless --overwrite
    assert main(["run", "circle", "--duration", "0.05", "--out", str(tmp_path / "r"), "--quiet"]) == 2
    assert "already holds a run" in capsys.readouterr().err
    assert main(["run", "circle", "--duration", "0.05", "--out", str(tmp_path / "r"), "--quiet", "--no-rerun",
                 "--overwrite"]) == 0
    assert json.loads((tmp_path / "r" / "summary.json").read_text())["steps"] == 6


def test_a_closed_pipe_exits_quietly(clean_run):
    r, w = os.pipe()
    os.close(r)  # the reader is gone before the first line (`| head -1` after it read one)
    proc = subprocess.run([*MJSPACE, "inspect", str(clean_run.out_dir)], stdout=w, stderr=subprocess.PIPE,
                          text=True, timeout=120)
    os.close(w)
    assert proc.returncode == 0 and proc.stderr == ""


def test_the_progress_line_clears_what_it_overwrites(monkeypatch):
    """The loop's bar (tqdm, sim/progress.py) on a terminal: a shorter status written over a
    longer one must not leave the old tail behind ("relaxed" then "solved" is not "solvedd")."""
    import io

    from mjspace.sim.progress import progress_bar

    class Tty(io.StringIO):
        def isatty(self):
            return True

    tty = Tty()
    monkeypatch.setattr(sys, "stderr", tty)
    bar = progress_bar(10, "circle (qp)", "step")
    assert not bar.disable
    bar.set_postfix_str("t=0.01 s  err=1 mm  relaxed", refresh=False)
    bar.update(1)
    bar.refresh()
    bar.set_postfix_str("t=0.02 s  err=1 mm  solved", refresh=False)
    bar.update(1)
    bar.refresh()
    screen: list[str] = []
    col = 0
    for ch in tty.getvalue():  # a terminal: \r returns to the start, characters overwrite
        if ch == "\r":
            col = 0
            continue
        if col < len(screen):
            screen[col] = ch
        else:
            screen.append(ch)
        col += 1
    line = "".join(screen).rstrip()
    assert line.endswith("solved]")  # tqdm puts the postfix in brackets; nothing of "relaxed]" after it
    # a bar starts no thread (tqdm's monitor): `mjspace paper` forks to draw its figures
    assert not [t.name for t in threading.enumerate() if "monitor" in t.name.lower()]
    bar.close()


def test_version(capsys):
    proc = subprocess.run([*MJSPACE, "--version"], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0 and proc.stdout.startswith("mjspace ")


def test_python_dash_m_mjspace_is_the_command():
    """`python -m mjspace` runs the same command, exit codes included (2 for a bad argument)."""
    ok = subprocess.run([sys.executable, "-m", "mjspace", "--version"], capture_output=True, text=True, timeout=60)
    assert ok.returncode == 0 and ok.stdout == subprocess.run([*MJSPACE, "--version"], capture_output=True,
                                                              text=True, timeout=60).stdout
    bad = subprocess.run([sys.executable, "-m", "mjspace", "run", "no_such_scenario"], capture_output=True,
                         text=True, timeout=60)
    assert bad.returncode == 2 and "Traceback" not in bad.stderr, bad.stderr
