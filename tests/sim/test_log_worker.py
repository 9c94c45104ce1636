"""The log worker runs the loop's bookkeeping in order, only inside the windows the loop opens
around its plant steps, hands its first error to the loop, and changes none of a run's figures."""

from __future__ import annotations

import threading
import time

import numpy as np
import pytest

from mjspace.scenario.toml_io import load_scenario, with_overrides
from mjspace.sim import loop as loop_module
from mjspace.sim.factory import build_simulation
from mjspace.sim.log_worker import MAX_BACKLOG, LogWorker

STEP = 0.01  # [s] a stand-in for mj_step: time.sleep releases the GIL as MuJoCo does


def _calibrated() -> LogWorker:
    """A worker that has seen two plant steps of STEP (its windows' deadlines come from them)."""
    w = LogWorker()
    for _ in range(2):
        with w.window():
            time.sleep(STEP)
    return w


def test_items_run_in_order_on_the_worker_inside_windows_only():
    w = _calibrated()
    ran: list[tuple[int, str]] = []
    for i in range(5):
        w.submit(lambda i=i: ran.append((i, threading.current_thread().name)))
    time.sleep(3 * STEP)
    assert ran == []  # no window open: nothing runs beside the loop's own code
    with w.window():
        time.sleep(STEP)
    assert [i for i, _ in ran] == list(range(5))
    assert {name for _, name in ran} == {"mjspace-log-worker"}
    w.submit(lambda: ran.append((5, threading.current_thread().name)))
    w.drain()  # what is left runs here, in order
    assert ran[-1] == (5, threading.current_thread().name)


def test_a_window_starts_no_item_after_its_deadline():
    """Items of 40 % of a step each: at most two start in a window (deadline at 75 %), and the
    loop waits for the one under way when the step ends."""
    w = _calibrated()
    ran: list[int] = []
    for i in range(6):
        w.submit(lambda i=i: (time.sleep(0.4 * STEP), ran.append(i)))
    with w.window():
        time.sleep(STEP)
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
            time.sleep(STEP)
    w.submit(lambda: ran.append(3))  # after an error nothing more is logged
    w.drain()
    assert ran == [0]


def test_unthreaded_items_run_at_once_in_the_loops_thread():
    w = LogWorker(threaded=False)
    ran: list[str] = []
    w.submit(lambda: ran.append(threading.current_thread().name))
    assert ran == [threading.current_thread().name]
    with w.window():
        pass
    w.drain()


def test_a_run_without_recorders_keeps_its_bookkeeping_in_the_loops_thread(monkeypatch):
    """Logs off (the paper's runs, a sweep's): no thread; logs on: the worker thread if a core is
    free for it, unless the run is told otherwise."""
    made: list[bool] = []

    def worker(threaded: bool) -> LogWorker:
        made.append(threaded)
        return LogWorker(threaded=threaded)

    monkeypatch.setattr(loop_module, "LogWorker", worker)
    monkeypatch.setattr(loop_module, "core_free", lambda: True)
    sim = build_simulation(with_overrides(load_scenario("circle"), **{"trajectory.duration": 0.05}))
    sim.run()

    class Keep:
        def record(self, rec):
            pass

    sim.run([Keep()])
    sim.run([Keep()], log_thread=False)  # the bench's one-thread circle
    monkeypatch.setattr(loop_module, "core_free", lambda: False)
    sim.run([Keep()])  # no core free for it: the loop's thread
    assert made == [False, True, False, False]


def test_a_core_is_free_below_one_load_unit_under_the_core_count(monkeypatch):
    from mjspace.sim import log_worker

    monkeypatch.setattr(log_worker.os, "cpu_count", lambda: 2)
    for load, free in ((0.4, True), (1.0, True), (1.3, False), (4.0, False)):
        monkeypatch.setattr(log_worker.os, "getloadavg", lambda load=load: (load, load, load))
        assert log_worker.core_free() is free, load


def test_a_backlog_beyond_the_bound_runs_on_the_loop():
    w = LogWorker()  # never given a window
    ran: list[int] = []
    for i in range(MAX_BACKLOG + 10):
        w.submit(lambda i=i: ran.append(i))
    assert ran == list(range(10))
    w.drain()
    assert ran == list(range(MAX_BACKLOG + 10))


@pytest.mark.parametrize("name", ["circle", "circle_drifting_obstacle"])
def test_a_run_with_the_worker_is_bit_for_bit_the_run_without(name, monkeypatch):
    """Every trace column (the control step's wall time aside), the clearance figures kept for the
    summary and the records' figures the worker fills (judge, clearance, the reference's quaternion,
    the base's rotation, the joint-range margin) equal a run whose
    bookkeeping runs inline; circle_drifting_obstacle: a floating obstacle, its clearance pairs."""
    sc = with_overrides(load_scenario(name), **{"trajectory.duration": 0.6})

    def run(inline: bool):
        monkeypatch.setattr(loop_module, "LogWorker", lambda threaded: LogWorker(threaded=threaded and not inline))
        sim = build_simulation(sc)
        records = []

        class Keep:
            def record(self, rec):
                records.append(
                    (rec.step, rec.clearance_min, rec.clearance_pair, rec.momentum_model.tobytes())
                    + (rec.target_quat_des.tobytes(), rec.base_rotation, rec.joint_range_margin)
                )

        res = sim.run([Keep()])
        return res, sim.clearance_low, records

    (a, low_a, rec_a), (b, low_b, rec_b) = run(inline=True), run(inline=False)
    assert a.ended == b.ended == "completed"
    assert a.trace.columns() == b.trace.columns()
    for key in a.trace.columns():
        if key != "control_time":
            assert a.trace.array(key).tobytes() == b.trace.array(key).tobytes(), key
    assert low_a is not None and low_a.tobytes() == low_b.tobytes()
    assert rec_a == rec_b and len(rec_a) == len(a.trace)
    assert np.all(np.isfinite(a.trace.array("clearance_min")))
