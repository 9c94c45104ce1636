"""`mjspace sweep`: the sweep file, the process pool and Ray giving one table, faults as rows,
resume after SIGTERM, and the report. Runs are short (0.05 to 0.5 s of simulated time)."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from mjspace.cli import main as cli_main
from mjspace.errors import ConfigError
from mjspace.sweep import (InlineExecutor, LocalPool, RayExecutor, load_sweep, read_table, run_points, run_sweep,
                           sweep_from_dict, tasks_for)
from mjspace.sweep.executors import Completion
from mjspace.sweep.point import VOLATILE_PREFIXES
from mjspace.sweep.report import write_sweep_report

ISSUE_FILE = """\
base = "circle"                  # a packaged scenario name or a scenario file
mode = "grid"                    # grid | zip
repeats = 1
[axes]
"controller.method" = ["qp", "pi"]
"controller.alpha" = { range = [0.0, 50.0], num = 3 }
"trajectory.duration" = [0.5]
"model.grasp_branch" = { choice = [0, 1], draws = 2, seed = 7 }
"""

# Six points of 0.5 s: three controllers from two grasp branches.
SIX = """\
base = "circle"
mode = "zip"
[set]
"trajectory.duration" = 0.5
[axes]
"controller.method" = ["qp", "pi", "gp", "qp", "pi", "gp"]
"model.grasp_branch" = [0, 0, 0, 1, 1, 1]
"""


def _write(tmp_path: Path, text: str, name: str = "s.toml") -> Path:
    p = tmp_path / name
    p.write_text(text)
    return p


# --------------------------------------------------------------------------------------
# the sweep file
# --------------------------------------------------------------------------------------

def test_the_issue_file_works_as_written(tmp_path):
    spec = load_sweep(_write(tmp_path, ISSUE_FILE))
    assert len(spec.points) == 2 * 3 * 1 * 2
    assert [p.values["controller.alpha"] for p in spec.points[:6:2]] == [0.0, 25.0, 50.0]
    branches = [p.values["model.grasp_branch"] for p in spec.points[:2]]
    assert set(branches) <= {0, 1}
    # reproducible: the same seed gives the same draws; every point's scenario carries its values
    assert [p.values for p in load_sweep(tmp_path / "s.toml").points] == [p.values for p in spec.points]
    for p in spec.points:
        assert p.scenario.controller.method == p.values["controller.method"]
        assert p.scenario.model.grasp_branch == p.values["model.grasp_branch"]
        assert p.scenario.trajectory.duration == 0.5


def test_random_axes_groups_and_repeats():
    d = {"base": "circle", "repeats": 2,
         "axes": {"trajectory.center": {"uniform": [[1.6, -0.1, 0.0], [1.8, 0.1, 0.0]], "draws": 50, "seed": 3,
                                        "group": "grasp"},
                  "model.grasp_branch": {"choice": [0, 1, 2], "draws": 50, "seed": 4, "group": "grasp"},
                  "controller.feedback_gain": {"normal": [40.0, 2.0], "draws": 50, "seed": 5, "group": "grasp"},
                  "controller.method": ["qp", "pi"]}}
    spec = sweep_from_dict(d)
    assert len(spec.points) == 50 * 2 * 2  # the group is zipped, then crossed with the methods; x2 repeats
    c = np.array([p.values["trajectory.center"] for p in spec.points])
    assert np.all((c[:, 0] >= 1.6) & (c[:, 0] <= 1.8) & (np.abs(c[:, 1]) <= 0.1) & (c[:, 2] == 0.0))
    assert len({tuple(x) for x in c}) == 50
    g = np.array([p.values["controller.feedback_gain"] for p in spec.points[::4]])
    assert abs(g.mean() - 40.0) < 2.0 and 1.0 < g.std() < 3.0  # 50 normal draws of sd 2
    assert [p.repeat for p in spec.points[:4]] == [0, 1, 0, 1]
    assert {p.values["model.grasp_branch"] for p in spec.points} == {0, 1, 2}


@pytest.mark.parametrize("axes, field", [
    ({"controller.alphx": [1.0]}, "controller.alphx"),                     # unknown field
    ({"controller.alpha": [10.0, -1.0]}, "controller.alpha"),              # out of range, second value
    ({"controller.method": ["qp", "nope"]}, "controller.method"),
    ({"controller.alpha": {"range": [0, 1]}}, "controller.alpha"),         # neither num nor step
    ({"controller.alpha": {"uniform": [0, 1], "draws": 3}}, "controller.alpha.seed"),
    ({"model.grasp_branch": {"uniform": [0, 2], "draws": 2, "seed": 1}}, "model.grasp_branch"),  # not whole
    ({"trajectory.attitude": [[0.0, 0.0, 4.0]]}, "trajectory.attitude"),  # |rotation| > pi
])
def test_invalid_axes_exit_2_naming_the_field_before_anything_runs(tmp_path, capsys, axes, field):
    with pytest.raises(ConfigError) as exc:
        sweep_from_dict({"base": "circle", "axes": axes})
    assert field in str(exc.value)
    import tomllib  # noqa: F401 - the same through the command line, from a file
    lines = ['base = "circle"', "[axes]"] + [f'"{k}" = {_toml(v)}' for k, v in axes.items()]
    f = _write(tmp_path, "\n".join(lines) + "\n")
    out = tmp_path / "out"
    assert cli_main(["sweep", str(f), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert field in err and "Traceback" not in err
    assert not out.exists()


def test_zip_needs_equal_lengths_and_bad_top_level_keys():
    with pytest.raises(ConfigError, match="equal length"):
        sweep_from_dict({"base": "circle", "mode": "zip", "axes": {"controller.alpha": [1.0, 2.0],
                                                                     "controller.method": ["qp"]}})
    with pytest.raises(ConfigError, match="did you mean 'axes'"):
        sweep_from_dict({"base": "circle", "axis": {}})
    with pytest.raises(ConfigError, match="base"):
        sweep_from_dict({"base": "circel"})


def _toml(v) -> str:
    if isinstance(v, dict):
        return "{ " + ", ".join(f"{k} = {_toml(x)}" for k, x in v.items()) + " }"
    if isinstance(v, list):
        return "[" + ", ".join(_toml(x) for x in v) + "]"
    return json.dumps(v)


# --------------------------------------------------------------------------------------
# faults are rows
# --------------------------------------------------------------------------------------

def test_a_faulting_point_and_a_raising_point_are_rows(tmp_path):
    spec = sweep_from_dict({"base": "circle", "mode": "zip", "set": {"trajectory.duration": 0.05,
                                                                     "controller.method": "pi"},
                            "axes": {"plant.weld_tear_pos": [1e-15, 0.01],  # no weld holds to 1e-15 m: a fault
                                     "trajectory.center": [[1.7, 0.0, 0.0], [7.0, 0.0, 0.0]]}})  # out of reach
    res = run_sweep(spec, tmp_path, InlineExecutor(), logs=False)
    assert res.ran == 2 and res.failed == 2 and not res.interrupted
    rows = read_table(tmp_path).to_pylist()
    assert [r["outcome"] for r in rows] == ["fault", "error"]
    assert "weld" in rows[0]["cause"] and rows[0]["verdict"] == "FAIL"
    assert rows[0]["steps"] >= 1 and rows[0]["momentum.max_abs_P"] is not None  # its figures up to the fault
    assert "UnreachableError" in rows[1]["cause"] and rows[1]["verdict"] == "FAIL"
    assert (tmp_path / rows[1]["run_dir"] / "error.txt").exists()
    # a rerun skips both: a fault is a result, not a lost point
    again = run_sweep(spec, tmp_path, InlineExecutor(), logs=False)
    assert again.skipped == 2 and again.ran == 0


THREE_SHORT = {"base": "circle", "mode": "zip", "set": {"trajectory.duration": 0.05},
               "axes": {"controller.method": ["pi", "gp", "qp"]}}


class _Recording(InlineExecutor):
    """This process's executor with room for two calls, one run per poll, its submissions logged."""

    capacity = 2

    def __init__(self, events: list):
        super().__init__()
        self.events = events

    def submit(self, tag, fn, arg):
        self.events.append("submit")
        super().submit(tag, fn, arg)


def test_a_freed_worker_gets_its_next_call_before_the_row_is_written(tmp_path):
    """The driver hands the next call out before it writes the finished one's row (a table part
    and a log line, 40 ms a run that the worker waited idle for), and the table is the same."""
    events: list[str] = []
    spec = sweep_from_dict(THREE_SHORT)
    res = run_points(tasks_for(spec.points, tmp_path, logs=False), tmp_path, _Recording(events),
                     on_row=lambda row: events.append("row"))
    assert events == ["submit", "submit", "submit", "row", "row", "row"]
    assert res.ran == 3 and [r["point"] for r in read_table(tmp_path).to_pylist()] == [0, 1, 2]


class _InterruptedWhileRefilling(_Recording):
    """Runs every queued call in one poll; then a Ctrl-C arrives as the next calls are handed out."""

    def poll(self, timeout):
        done = []
        while self._queue:
            done += super().poll(timeout)
        return done

    def submit(self, tag, fn, arg):
        if len(self.events) >= 2:
            raise KeyboardInterrupt
        super().submit(tag, fn, arg)


def test_rows_received_before_an_interruption_are_written(tmp_path):
    """Two calls finished, their rows not yet written, when the interruption comes: both rows are in
    the table (the third point is left for a resume), nothing finished is lost."""
    spec = sweep_from_dict(THREE_SHORT)
    res = run_points(tasks_for(spec.points, tmp_path, logs=False), tmp_path, _InterruptedWhileRefilling([]))
    assert res.interrupted and res.ran == 2
    assert [r["point"] for r in read_table(tmp_path).to_pylist()] == [0, 1]


def _die(arg):
    os._exit(3)


def _double(arg):
    return 2 * arg


def test_a_killed_pool_worker_loses_only_its_call():
    pool = LocalPool(1)
    pool.start()
    try:
        pool.submit("a", _die, 0)
        got: list[Completion] = []
        t0 = time.time()
        while not got and time.time() - t0 < 60:
            got = pool.poll(1.0)
        assert got[0].tag == "a" and got[0].died and "exit code 3" in got[0].error
        pool.submit("b", _double, 21)  # the pool replaced the dead worker
        got = []
        while not got and time.time() - t0 < 60:
            got = pool.poll(1.0)
        assert got[0].ok and got[0].value == 42
    finally:
        pool.close()


# --------------------------------------------------------------------------------------
# the pool and Ray give one table
# --------------------------------------------------------------------------------------

def _stable(rows):
    return [{k: v for k, v in r.items() if not k.startswith(VOLATILE_PREFIXES)} for r in rows]


@pytest.fixture(scope="module")
def pool_sweep(tmp_path_factory):
    d = tmp_path_factory.mktemp("sweep")
    f = _write(d, SIX, "six.toml")
    out = d / "pool"
    code = cli_main(["sweep", str(f), "--out", str(out), "--jobs", "2", "--no-logs", "--quiet"])
    return f, out, code


@pytest.mark.slow
def test_pool_and_local_ray_give_identical_tables(pool_sweep, tmp_path):
    import ray  # noqa: F401 - in the test extra: CI runs this for real
    f, pool_out, code = pool_sweep
    assert code == 0
    spec = load_sweep(f)
    res = run_sweep(spec, tmp_path / "ray", RayExecutor(num_cpus=2), logs=True)  # ray.init(num_cpus=2)
    assert res.ran == 6 and not res.interrupted
    a, b = read_table(pool_out).to_pylist(), read_table(tmp_path / "ray").to_pylist()
    assert len(a) == len(b) == 6
    assert _stable(a) == _stable(b)
    assert {r["controller"] for r in a} == {"qp", "pi", "gp"} and all(r["verdict"] == "PASS" for r in a)
    # both wrote their run folders; only the pool's were told to leave the logs out
    assert (tmp_path / "ray" / b[0]["run_dir"] / "run.mcap").exists()
    assert not (pool_out / a[0]["run_dir"] / "run.mcap").exists()
    assert (pool_out / a[0]["run_dir"] / "summary.json").exists()
    # the figures are the runs' own: the row's tracking error is the one in the run's summary.json
    s = json.loads((pool_out / a[0]["run_dir"] / "summary.json").read_text())
    assert a[0]["tracking.position_m.max"] == s["tracking"]["position_m"]["max"]


@pytest.mark.slow
def test_a_two_node_ray_cluster_gives_the_pools_table(pool_sweep, tmp_path):
    """The cluster path of the README: `mjspace sweep --ray HOST:PORT` from a separate driver
    process against a running cluster of two Ray nodes (two raylets with their own object stores
    and workers, here on one machine: ray.cluster_utils.Cluster, Ray's own way to start a
    multi-node cluster for tests). The table equals the pool's, and the points ran on both nodes."""
    from ray.cluster_utils import Cluster

    f, pool_out, code = pool_sweep
    assert code == 0
    env = {**os.environ, "RAY_worker_niceness": "0"}  # the nodes' workers at the driver's priority
    os.environ["RAY_worker_niceness"] = "0"
    cluster = Cluster(initialize_head=True, head_node_args={"num_cpus": 1, "include_dashboard": False})
    try:
        cluster.add_node(num_cpus=1)
        cluster.wait_for_nodes()
        out = tmp_path / "cluster"
        cmd = [sys.executable, "-m", "mjspace.cli", "sweep", str(f), "--out", str(out),
               "--ray", cluster.address, "--no-logs", "--quiet"]
        proc = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=900)
        assert proc.returncode == 0, proc.stderr[-2000:]
    finally:
        cluster.shutdown()
        os.environ.pop("RAY_worker_niceness", None)
    a, b = read_table(pool_out).to_pylist(), read_table(out).to_pylist()
    assert _stable(a) == _stable(b)
    assert all(r["worker_node"] == "" for r in a)  # the pool is not on Ray
    nodes = {r["worker_node"] for r in b}
    assert len(nodes) == 2 and "" not in nodes, nodes  # 6 points of one CPU each over 2 nodes of 1 CPU
    sessions = [json.loads(line) for line in (out / "sessions.jsonl").read_text().splitlines()]
    assert sessions[-1]["executor"] == "ray" and sessions[-1]["workers"] == 2


@pytest.mark.parametrize("name, points", [("grasp_population", 600), ("target_mass", 18), ("qp_alpha_rate", 16)])
def test_packaged_sweeps_load_and_report_real_columns(name, points, pool_sweep):
    """Each packaged sweep resolves to the number of points its file states, and the figures its
    [report] names are columns of a real run's row (the pool sweep's table), so its report can be drawn."""
    from mjspace.sweep.spec import sweep_names

    assert name in sweep_names()
    spec = load_sweep(name)
    assert len(spec.points) == points
    columns = set(read_table(pool_sweep[1]).column_names)
    named = set(spec.figures) | set(spec.thresholds)
    assert named and named <= columns, named - columns


@pytest.mark.slow
def test_report_from_the_table(pool_sweep, tmp_path):
    f, pool_out, _ = pool_sweep
    path = write_sweep_report(pool_out, out=tmp_path)
    text = path.read_text()
    assert "| qp | 2 | 2 | 0 | 0 | 2 | 0 |" in text and "runs/min" in text
    png = tmp_path / "figures" / "model_grasp_branch.png"
    assert png.stat().st_size > 5000
    assert cli_main(["sweep", "report", str(pool_out), "--figures", "no.such.column"]) == 2


# --------------------------------------------------------------------------------------
# resume after SIGTERM
# --------------------------------------------------------------------------------------

@pytest.mark.slow
def test_resume_after_sigterm_runs_only_the_points_left(tmp_path):
    f = _write(tmp_path, SIX.replace('"trajectory.duration" = 0.5', '"trajectory.duration" = 0.3'))
    out = tmp_path / "out"
    cmd = [sys.executable, "-m", "mjspace.cli", "sweep", str(f), "--out", str(out), "--jobs", "1", "--no-logs"]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    t0 = time.time()
    while time.time() - t0 < 240 and len(list((out / "parts").glob("*.parquet")) if (out / "parts").is_dir()
                                             else []) < 2:
        time.sleep(0.2)
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    first = read_table(out).to_pylist()  # readable after the interruption
    assert 2 <= len(first) < 6
    stamps = {r["key"]: (r["timing.finished_unix"], (out / r["run_dir"] / "summary.json").stat().st_mtime_ns)
              for r in first}
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=400)
    assert done.returncode == 0, done.stderr
    rows = read_table(out).to_pylist()
    assert len(rows) == 6 and [r["point"] for r in rows] == list(range(6))
    for r in rows:  # the finished points were not run again
        if r["key"] in stamps:
            assert (r["timing.finished_unix"], (out / r["run_dir"] / "summary.json").stat().st_mtime_ns) == \
                stamps[r["key"]]
    sessions = [json.loads(x) for x in (out / "sessions.jsonl").read_text().splitlines()]
    assert sessions[0]["interrupted"] and sessions[1]["skipped"] == len(first)
    assert sessions[1]["ran"] == 6 - len(first)
    assert not list((out / "parts").glob("*.parquet"))  # merged into results.parquet
