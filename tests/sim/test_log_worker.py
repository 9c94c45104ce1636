"""The log worker runs the loop's bookkeeping in order, only inside the windows the loop opens
around its plant steps, hands its first error to the loop, turns its thread off where that is
slower, and changes none of a run's figures or logs, whatever ends the run."""

from __future__ import annotations

import functools
import json
import os
import signal
import threading
import time
from collections.abc import Callable
from pathlib import Path

import mujoco
import numpy as np
import pytest
from mcap.reader import make_reader
from rerun.chunk import RrdReader

from mjspace.control import Command
from mjspace.scenario.toml_io import load_scenario, with_overrides
from mjspace.sim import log_worker
from mjspace.sim import loop as loop_module
from mjspace.sim.factory import build_simulation
from mjspace.sim.log_worker import BLOCK, MAX_BACKLOG, RUNS, LogWorker, ThreadGate
from mjspace.sim.loop import Simulation
from mjspace.sim.runner import execute

# A plant step as the loop's: MuJoCo stepping a free body (it releases the GIL and takes CPU time,
# which the window's deadline is a share of), about 10 ms of it.
_XML = '<mujoco><worldbody><body><freejoint/><geom size=".1"/></body></worldbody></mujoco>'
_M = mujoco.MjModel.from_xml_string(_XML)
_D = mujoco.MjData(_M)


def _substeps_for(seconds: float) -> int:
    t0 = time.perf_counter()
    mujoco.mj_step(_M, _D, 2000)
    return max(1, int(2000 * seconds / (time.perf_counter() - t0)))


SUBSTEPS = _substeps_for(0.01)


def _plant_step() -> None:
    mujoco.mj_step(_M, _D, SUBSTEPS)


def _calibrated() -> LogWorker:
    """A worker always on its thread that has seen two plant steps (its deadlines come from them)."""
    w = LogWorker(thread=True)
    for _ in range(2):
        with w.window():
            _plant_step()
    return w


def test_items_run_in_order_on_the_worker_inside_windows_only():
    w = _calibrated()
    ran: list[tuple[int, str]] = []
    for i in range(5):
        w.submit(lambda i=i: ran.append((i, threading.current_thread().name)))
    time.sleep(0.03)
    assert ran == []  # no window open: nothing runs beside the loop's own code
    with w.window():
        _plant_step()
    assert [i for i, _ in ran] == list(range(5))
    assert {name for _, name in ran} == {"mjspace-log-worker"} and w.items_on_thread == 5
    w.submit(lambda: ran.append((5, threading.current_thread().name)))
    w.drain()  # what is left runs here, in order
    assert ran[-1] == (5, threading.current_thread().name)


def test_a_window_starts_no_item_that_would_end_after_the_plant_step():
    """Items of 40 % of a plant step each, of one kind: the first starts at once, the second
    (0.4 + 0.4 of the step) still does, the third (0.8 + 0.4) waits for the next window."""
    w = _calibrated()
    ran: list[int] = []
    c0 = time.thread_time()
    _plant_step()
    step_cpu = time.thread_time() - c0  # [s] what the window's end is estimated from

    def nap(i: int) -> None:
        time.sleep(0.4 * step_cpu)
        ran.append(i)

    for i in range(6):
        w.submit(functools.partial(nap, i))
    with w.window():
        _plant_step()
    assert 1 <= len(ran) <= 2
    w.drain()
    assert ran == list(range(6))


def test_the_first_error_comes_out_of_the_next_window_and_ends_the_logging():
    w = _calibrated()
    ran: list[int] = []

    def fail() -> None:
        raise OSError("disk full")

    w.submit(lambda: ran.append(0))
    w.submit(fail)
    w.submit(lambda: ran.append(2))
    with pytest.raises(OSError, match="disk full"):
        with w.window():
            _plant_step()
    w.submit(lambda: ran.append(3))  # after an error nothing more is logged
    w.drain()
    assert ran == [0]


def test_without_the_thread_items_run_at_once_in_the_loops_thread():
    w = LogWorker(thread=False)
    ran: list[str] = []
    w.submit(lambda: ran.append(threading.current_thread().name))
    assert ran == [threading.current_thread().name]
    with w.window():
        pass
    w.drain()
    assert w.items_on_thread == 0


def test_a_backlog_beyond_the_bound_runs_on_the_loop():
    w = LogWorker(thread=True)  # never given a window
    ran: list[int] = []
    for i in range(MAX_BACKLOG + 10):
        w.submit(lambda i=i: ran.append(i))
    assert ran == list(range(10))
    w.drain()
    assert ran == list(range(MAX_BACKLOG + 10))


def _gate_ways(wall: Callable[[bool, int], float], periods: int) -> list[bool]:
    """The way the gate runs each of `periods` periods when period k takes wall(on, k) [s]."""
    g, ways = ThreadGate(core_free=lambda: True), []
    for k in range(periods):
        ways.append(g.on)
        g.period(wall(g.on, k))
    return ways


TRIAL = [True] * BLOCK + [False] * BLOCK


def test_the_gate_keeps_the_thread_where_it_is_faster_and_tries_again_later():
    ways = _gate_ways(lambda on, k: 1.5e-3 if on else 2.0e-3, 60 * BLOCK)
    run = RUNS[0] * BLOCK
    assert ways[: 4 * BLOCK] == 2 * TRIAL  # a trial, and again: the change holds only if both agree
    assert ways[4 * BLOCK : 4 * BLOCK + run] == [True] * run  # the thread won: it runs on
    assert ways[4 * BLOCK + run : 6 * BLOCK + run] == TRIAL  # the next trial
    assert ways[6 * BLOCK + run : 6 * BLOCK + 3 * run] == [True] * (2 * run)  # won again: twice as long
    assert sum(ways) / len(ways) > 0.85


def test_the_gate_keeps_the_loops_thread_where_the_thread_is_slower():
    ways = _gate_ways(lambda on, k: 3.0e-3 if on else 2.0e-3, 40 * BLOCK)
    run = RUNS[0] * BLOCK
    assert ways[: 2 * BLOCK] == TRIAL
    assert ways[2 * BLOCK : 2 * BLOCK + run] == [False] * run
    assert sum(ways) / len(ways) < 0.15  # only the trials' thread blocks, ever rarer


def test_one_trial_slowed_by_a_burst_makes_no_run_on_the_slower_thread():
    """The thread slower throughout, but the loop's thread's block of the second trial hit by a
    burst (5 ms periods): the trial is tried again, and the loop's thread runs on."""
    second_off = range(2 * BLOCK + RUNS[0] * BLOCK + BLOCK, 2 * BLOCK + RUNS[0] * BLOCK + 2 * BLOCK)
    ways = _gate_ways(lambda on, k: 3.0e-3 if on else (5.0e-3 if k in second_off else 2.0e-3), 40 * BLOCK)
    start = 2 * BLOCK + RUNS[0] * BLOCK
    assert ways[start : start + 4 * BLOCK] == 2 * TRIAL  # the burst's trial, tried again at once
    assert not any(ways[start + 4 * BLOCK : start + 4 * BLOCK + RUNS[0] * BLOCK])


def test_no_trial_without_an_idle_core():
    """No core idle for the thread at any trial's start: every period in the loop's thread, the
    count asked at the start and after each run of RUNS[0] blocks; a core idle again: a trial."""
    free = [False]
    asked: list[int] = []
    g = ThreadGate(core_free=lambda: asked.append(1) or free[0])
    ways = []
    for _ in range(3 * RUNS[0] * BLOCK):
        ways.append(g.on)
        g.period(2.0e-3)
    assert not any(ways) and len(asked) == 4
    free[0] = True  # the run the last count began ends first: then a trial
    for _ in range(2 * RUNS[0] * BLOCK):
        ways.append(g.on)
        g.period(2.0e-3)
    assert not any(ways[: 4 * RUNS[0] * BLOCK]) and ways[4 * RUNS[0] * BLOCK :][:BLOCK] == [True] * BLOCK


def test_a_core_is_free_when_fewer_tasks_run_than_cores(monkeypatch):
    """Linux's count of running tasks (this test's own thread among them) against the cores."""
    if not os.path.exists("/proc/loadavg"):
        pytest.skip("no /proc/loadavg")
    monkeypatch.setattr(log_worker.os, "sched_getaffinity", lambda pid: set(range(1_000_000)))
    assert log_worker.core_free()
    monkeypatch.setattr(log_worker.os, "sched_getaffinity", lambda pid: {0})
    assert not log_worker.core_free()  # this thread runs: no core beside it


def test_the_thread_only_for_runs_with_recorders(monkeypatch):
    """Logs off (the paper's runs, a sweep's): no thread; logs on: the gated thread, unless the
    run is told otherwise."""
    made: list[bool | None] = []

    def worker(thread: bool | None) -> LogWorker:
        made.append(thread)
        return LogWorker(thread)

    monkeypatch.setattr(loop_module, "LogWorker", worker)
    sim = build_simulation(with_overrides(load_scenario("circle"), **{"trajectory.duration": 0.05}))

    class Keep:
        def record(self, rec):
            pass

    sim.run()
    sim.run([Keep()])
    sim.run([Keep()], log_thread=False)  # the bench's one-thread circle
    sim.run([Keep()], log_thread=True)  # and its log-thread circle
    assert made == [False, None, False, True]


@pytest.mark.parametrize("name", ["circle", "circle_drifting_obstacle"])
def test_a_run_with_the_worker_is_bit_for_bit_the_run_without(name, monkeypatch):
    """Every trace column (the control step's wall time aside), the clearance figures kept for the
    summary and the records' figures the worker fills (judge, clearance, the reference's quaternion,
    the base's rotation, the joint-range margin) equal a run whose bookkeeping runs inline;
    circle_drifting_obstacle: a floating obstacle, its clearance pairs."""
    sc = with_overrides(load_scenario(name), **{"trajectory.duration": 0.6})
    workers: list[LogWorker] = []

    def worker(thread: bool | None) -> LogWorker:
        workers.append(LogWorker(thread))
        return workers[-1]

    monkeypatch.setattr(loop_module, "LogWorker", worker)

    def run(thread: bool):
        sim = build_simulation(sc)
        records = []

        class Keep:
            def record(self, rec):
                records.append(
                    (rec.step, rec.clearance_min, rec.clearance_pair, rec.momentum_model.tobytes())
                    + (rec.target_quat_des.tobytes(), rec.base_rotation, rec.joint_range_margin)
                )

        res = sim.run([Keep()], log_thread=thread)
        return res, sim.clearance_low, records

    (a, low_a, rec_a), (b, low_b, rec_b) = run(False), run(True)
    assert workers[0].items_on_thread == 0 and workers[1].items_on_thread > len(b.trace)  # it did run there
    assert a.ended == b.ended == "completed"
    assert a.trace.columns() == b.trace.columns()
    for key in a.trace.columns():
        if key != "control_time":
            assert a.trace.array(key).tobytes() == b.trace.array(key).tobytes(), key
    assert low_a is not None and low_a.tobytes() == low_b.tobytes()
    assert rec_a == rec_b and len(rec_a) == len(a.trace)
    assert np.all(np.isfinite(a.trace.array("clearance_min")))


# ---------------------------------------------------------------------------------------
# The run folder, read back by the real readers
# ---------------------------------------------------------------------------------------


def _logs(run_dir: Path) -> dict:
    """A run folder's contents less its wall-clock figures: summary.json less "timing",
    timeseries.npz less control_time, the MCAP's messages (the command's control_time left out)
    and the RRD's chunks (row ids and the docs, which carry the timing, left out)."""
    summary = json.loads((run_dir / "summary.json").read_text())
    summary.pop("timing")
    with np.load(run_dir / "timeseries.npz", allow_pickle=False) as z:
        npz = {k: z[k].tobytes() for k in z.files if k != "control_time"}
    messages = []
    with open(run_dir / "run.mcap", "rb") as f:
        for _s, ch, m in make_reader(f).iter_messages(log_time_order=True):
            data = m.data
            if ch.topic == "/mjspace/command":
                d = json.loads(data)
                d.pop("control_time")
                data = json.dumps(d).encode()
            messages.append((ch.topic, m.log_time, m.publish_time, m.sequence, data))
    chunks = []
    for c in RrdReader(run_dir / "run.rrd").stream().collect().stream():
        if c.entity_path.startswith("/docs/"):
            continue
        rb = c.to_record_batch()
        cols = {n: rb.column(n).to_pylist() for n in rb.schema.names if "RowId" not in n}
        chunks.append((c.entity_path, c.is_static, repr(sorted(cols.items()))))
    return {"summary": summary, "npz": npz, "mcap": messages, "rrd": sorted(chunks)}


def _counts(run_dir: Path) -> dict[str, int]:
    with open(run_dir / "run.mcap", "rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None and summary.statistics is not None
    return {summary.channels[k].topic: v for k, v in summary.statistics.channel_message_counts.items()}


def test_the_run_folder_with_the_thread_is_the_one_without(tmp_path):
    """Circle 2 s with both logs, always on the thread and never: the same summary, timeseries,
    MCAP messages and RRD chunks (the wall-clock figures aside)."""
    sc = with_overrides(load_scenario("circle"), **{"trajectory.duration": 2.0})
    logs = {}
    for thread in (True, False):
        out = execute(sc, tmp_path / str(thread) / "run", mcap=True, rerun=True, log_thread=thread)
        assert out.summary["ended"] == "completed"
        logs[thread] = _logs(tmp_path / str(thread) / "run")
    for part in logs[False]:
        assert logs[True][part] == logs[False][part], part


def _at_step(k: int, act):
    """A `setup` for execute: the controller calls act(command) on its k-th call, returns what it gives."""

    def setup(sim: Simulation) -> None:
        real = sim.controller

        class At:
            needs_gradient = real.needs_gradient
            calls = 0

            def __call__(self, terms):
                cmd = real(terms)
                if self.calls == k:
                    cmd = act(cmd)
                self.calls += 1
                return cmd

        sim.controller = At()

    return setup


def _poison(cmd: Command) -> Command:
    return Command(thetadot=np.full_like(cmd.thetadot, np.nan), status="solved")


def _sigterm(cmd: Command) -> Command:
    os.kill(os.getpid(), signal.SIGTERM)
    return cmd


@pytest.mark.parametrize(("act", "ended"), [(_poison, "fault"), (_sigterm, "interrupted")])
def test_a_run_ending_midway_on_the_thread_leaves_its_logs_readable(tmp_path, act, ended):
    """A fault (a NaN command) or SIGTERM at step 60, the bookkeeping on the thread: the worker
    drains, and the summary, the timeseries, the MCAP and the RRD all end at the same step."""
    sc = with_overrides(load_scenario("circle"), **{"trajectory.duration": 1.0})
    out = execute(sc, tmp_path / "run", mcap=True, rerun=True, setup=_at_step(60, act), log_thread=True)
    s = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert out.result.ended == s["ended"] == ended and s["verdict"] == "FAIL"
    assert s["steps"] == 61  # steps 0..60
    with np.load(tmp_path / "run" / "timeseries.npz", allow_pickle=False) as z:
        assert len(z["time"]) == 61 and np.all(np.isfinite(z["momentum_model"]))
    assert _counts(tmp_path / "run")["/mjspace/state"] == 61
    steps = set()
    for c in RrdReader(tmp_path / "run" / "run.rrd").stream().collect().stream():
        if not c.is_static and "step" in c.timeline_names:
            steps.update(c.to_record_batch().column("step").to_pylist())
    assert steps == set(range(61))
