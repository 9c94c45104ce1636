"""The `mjspace` command as users meet it: exit statuses, one-paragraph errors, run folders."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time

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
    for name in ("summary.json", "timeseries.npz", "scenario.toml", "run.mcap", "run.rrd", "foxglove_layout.json"):
        assert (out / name).exists(), name
    printed = capsys.readouterr().out.splitlines()
    assert printed[-5:] == [f"open in Rerun:    rerun {out}/run.rrd",
                            f"open in Foxglove: {out}/run.mcap, layout {out}/foxglove_layout.json "
                            "(Layouts > Import from file)",
                            f"figure:           mjspace plot {out}", f"video:            mjspace render {out}",
                            f"what it holds:    mjspace inspect {out}"]
    s = json.loads((out / "summary.json").read_text())
    assert s["ended"] == "completed" and s["verdict"] == "PASS" and s["steps"] == 31
    assert main(["inspect", str(out)]) == 0
    text = capsys.readouterr().out
    assert "/tf" in text and "/mjspace/state" in text and "/world/robot/base" in text
    assert "  outcome:\n    scenario: self_motion" in text and "  validation:\n" in text
    assert main(["inspect", str(out), "--json"]) == 0
    rep = json.loads(capsys.readouterr().out)
    assert rep["summary"]["outcome"]["steps"] == 31 and rep["summary"]["validation"]["validation"]["passed"]
    assert {c["topic"]: c["messages"] for c in rep["mcap"]["channels"]}["/mjspace/state"] == 31
    assert rep["rrd"]["timelines"]["step"]["max"] == 30
    # a figure of the run
    assert main(["plot", str(out)]) == 0
    from matplotlib.image import imread

    img = imread(out / "run.png")
    assert img.shape[0] > 800 and img.shape[1] > 1000 and img[..., :3].std() > 0.05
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
    # midway, however loaded the machine (no progress lines when stderr is not a terminal): the
    # layout file appears with the first step; the schemas and channels written then add < 10 KB,
    # each chunk of 50 steps about 100 KB (2.2 KB per step measured), so 40 KB more = past step 50
    mcap, layout, t_end = out / "run.mcap", out / "foxglove_layout.json", time.monotonic() + 900
    while not layout.exists() and proc.poll() is None and time.monotonic() < t_end:
        time.sleep(0.02)
    first = mcap.stat().st_size if mcap.exists() else 0
    while proc.poll() is None and time.monotonic() < t_end and mcap.stat().st_size < first + 40_000:
        time.sleep(0.02)
    assert proc.poll() is None, "the run ended before it could be interrupted"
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


@pytest.mark.slow
def test_render_writes_a_video_of_the_logged_states(tmp_path):
    """`mjspace render` in its own process (MUJOCO_GL must be chosen before MuJoCo loads), EGL or OSMesa."""
    import glob
    import os

    import numpy as np

    out = tmp_path / "run"
    assert main(["run", "self_motion", "--duration", "0.2", "--out", str(out), "--quiet", "--no-rerun"]) == 0
    env = {**os.environ}
    env.pop("MUJOCO_GL", None)
    if not (glob.glob("/usr/lib/*/libEGL*.so*") or glob.glob("/usr/lib/*/libOSMesa*.so*")):
        pytest.skip("no EGL or OSMesa library (Debian: libegl1 or libosmesa6) for MuJoCo's offscreen renderer")
    r = subprocess.run([*MJSPACE, "render", str(out), "--size", "320x240", "--fps", "20", "--quiet"],
                       capture_output=True, text=True, timeout=600, env=env)
    if r.returncode != 0 and "EGL" in r.stderr:  # no EGL device: the software OSMesa path
        env["MUJOCO_GL"] = "osmesa"
        r = subprocess.run([*MJSPACE, "render", str(out), "--size", "320x240", "--fps", "20", "--quiet"],
                           capture_output=True, text=True, timeout=600, env=env)
    assert r.returncode == 0, r.stderr[-2000:]
    import imageio_ffmpeg

    gen = imageio_ffmpeg.read_frames(str(out / "run.mp4"))
    meta = next(gen)
    frames = [np.frombuffer(f, np.uint8).reshape(240, 320, 3) for f in gen]
    assert meta["size"] == (320, 240) and meta["fps"] == 20
    assert len(frames) == 5  # t = 0, 0.05, ..., 0.2 s
    lit = np.mean(frames[0].max(axis=2) > 100)  # the robot against the black background
    assert lit > 0.05, lit
