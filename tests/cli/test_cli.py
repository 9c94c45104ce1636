"""The `mjspace` command as users meet it: exit statuses, one-paragraph errors, run folders."""

from __future__ import annotations

import json
import signal
import subprocess
import sys

import pytest

from mjspace.cli import main

MJSPACE = [sys.executable, "-m", "mjspace.cli"]


def _cli(*args, timeout=120):
    return subprocess.run([*MJSPACE, *args], capture_output=True, text=True, timeout=timeout)


@pytest.mark.parametrize(
    "args, needle",
    [
        (["run", "circl"], "did you mean 'circle'"),
        (["run", "circle", "--rate-limit", "-1"], "controller.rate_limit"),
        (["run", "circle", "--duration", "0"], "trajectory.duration"),
        (["run", "circle", "--set", "controller.nonsense=1"], "controller.nonsense"),
        (["run", "circle", "--set", "plant.integrator=rk4"], "RK4"),
        (["run", "circle", "--controller", "mpc"], "invalid choice"),
        (["run", "circle", "--model", "/nowhere/robot.xml"], "does not exist"),
        (["validate", "/nowhere"], "no such run folder"),
        (["validate", "nowhere"], "no such run folder"),
        (["inspect", "/nowhere"], "no such run folder"),
        (["run", "circle", "--out", "/dev/null/x"], "/dev/null is not a folder"),
        (["paper", "--quick", "--out", "/dev/null/x"], "cannot write into /dev/null/x"),
        (["run", "sine", "--set", "trajectory.speed=1e20"], "trajectory.speed"),
    ],
)
def test_bad_input_exits_2_with_a_clear_message(args, needle, capsys):
    assert main(args) == 2
    err = capsys.readouterr().err
    assert needle in err and "Traceback" not in err


def test_bad_toml_file(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text("[trajectory\nkind = 'circle'\n")
    assert main(["run", str(bad)]) == 2
    err = capsys.readouterr().err
    assert "bad.toml" in err and "line" in err


def test_unreachable_target_exits_2(tmp_path, capsys):
    f = tmp_path / "far.toml"
    f.write_text('name = "far"\n[trajectory]\nkind = "hold"\nposition = [6.0, 0.0, 0.0]\nduration = 1.0\n')
    assert main(["run", str(f), "--out", str(tmp_path / "run")]) == 2
    err = capsys.readouterr().err
    assert "cannot reach" in err and "arm" in err


def test_no_traceback_without_debug_in_a_real_process():
    r = _cli("run", "circle", "--alpha", "nan")
    assert r.returncode == 2
    assert "controller.alpha" in r.stderr and "Traceback" not in r.stderr


def test_run_inspect_validate_end_to_end(tmp_path, capsys):
    out = tmp_path / "run"
    assert main(["run", "self_motion", "--duration", "0.3", "--out", str(out), "--quiet"]) == 0
    for name in ("summary.json", "timeseries.npz", "scenario.toml", "run.mcap", "run.rrd"):
        assert (out / name).exists(), name
    s = json.loads((out / "summary.json").read_text())
    assert s["ended"] == "completed" and s["verdict"] == "PASS" and s["steps"] == 31
    assert main(["inspect", str(out)]) == 0
    text = capsys.readouterr().out
    assert "/tf" in text and "/mjspace/state" in text
    assert main(["validate", str(out)]) == 0
    assert "PASS" in capsys.readouterr().out
    # the scenario file written beside the run reproduces it
    assert main(["run", str(out / "scenario.toml"), "--out", str(tmp_path / "again"), "--quiet",
                 "--no-mcap", "--no-rerun"]) == 0
    again = json.loads((tmp_path / "again" / "summary.json").read_text())
    assert again["manipulability"]["final"] == s["manipulability"]["final"]


def test_sigterm_midway_finishes_logs_and_marks_the_summary(tmp_path):
    out = tmp_path / "killed"
    proc = subprocess.Popen([*MJSPACE, "run", "circle", "--out", str(out)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    # midway, however loaded the machine: the progress line of step 50 (one line every 50
    # steps when stderr is not a terminal) says the loop is running
    for line in proc.stderr:
        if line.startswith("step") and int(line.split()[1].split("/")[0]) >= 50:
            break
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err
    s = json.loads((out / "summary.json").read_text())
    assert s["ended"] == "interrupted" and s["verdict"] == "FAIL"
    assert s["stopped_at"]["step"] > 0
    # both logs readable by their own readers, with the steps done so far
    from mcap.reader import make_reader

    with open(out / "run.mcap", "rb") as f:
        summary = make_reader(f).get_summary()
    counts = {summary.channels[k].topic: v for k, v in summary.statistics.channel_message_counts.items()}
    assert counts["/mjspace/state"] == s["steps"]
    from rerun.chunk import RrdReader

    store = RrdReader(str(out / "run.rrd")).stream().collect()
    assert store is not None
