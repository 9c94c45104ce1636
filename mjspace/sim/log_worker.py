"""The loop's bookkeeping on a second thread, while the plant steps in C, where that pays.

MuJoCo releases the GIL inside ``mj_step``, so for the ~1 ms of a control period's physics the
interpreter is free. The loop hands its bookkeeping (the work that only reads copies: the
clearance figures, the analytical model's judgement, the trace rows, the recorders) to a
:class:`LogWorker` as items, callables run one at a time in the order they came. On its thread
the worker runs them only inside a *window* the loop opens around each plant step, and starts
none that would not end before the plant step does by its kind's last duration (the plant step's
end estimated from its CPU time, measured in the loop's thread: a wait for the GIL does not
lengthen it, as a wall time would, and so the next window); the loop's own Python code never
runs beside an item. The same code runs in the same order as it would inline: the results are bit
for bit those of a run without the thread. The first error an item raises comes out of the loop
at the next window's end or at :meth:`LogWorker.drain`.

The thread pays only while the OS runs it beside the loop's thread, on a core of its own. Where
none is free the two threads take turns on one core, and each turn costs the loop a wake-up
(measured on 2 cores with a CPU-bound process beside: the loop's windows grew from 1.05 to 1.8 ms,
the loop waited 0.46 ms a window for the worker, and the process took 10 % more CPU). So the
worker weighs it as it goes (:class:`ThreadGate`): a block of control periods with the thread
against the next block without, by their mean wall time; the faster way runs on, for longer each
time it wins again, until the next such trial (a change of the faster way tried twice), and a
trial starts only when a core is idle for the thread at that moment (:func:`core_free`).
"""

from __future__ import annotations

import collections
import os
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager

__all__ = ["LogWorker", "ThreadGate", "core_free", "MAX_BACKLOG", "BLOCK", "RUNS"]

# Items waiting beyond this many (the worker not given a core): the loop runs the oldest itself,
# so a run's memory and its logs' lag stay bounded (~40 control steps).
MAX_BACKLOG = 200
BLOCK = 25  # control periods of a trial block (0.25 s at 10 ms)
RUNS = (8, 64)  # [blocks] the winner's run after a trial: first, and at most (doubling while it wins)


def core_free() -> bool:
    """Whether a core is idle now for the worker's thread: fewer tasks running or waiting to run
    than cores this process may use, the loop's own thread among them (the 4th field of Linux's
    /proc/loadavg, "running/total"); True where the OS gives no such count (the trials alone
    decide)."""
    try:
        with open("/proc/loadavg") as f:
            running = int(f.read().split()[3].split("/")[0])
    except (OSError, ValueError, IndexError):
        return True
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1
    return running < cores


class ThreadGate:
    """Whether the worker's thread pays, tried: a block of BLOCK control periods on the thread,
    the next block in the loop's thread, the smaller mean wall time per period wins. The winner
    runs on for RUNS[0] blocks, twice as long each time it wins again (up to RUNS[1]), then the
    next trial. A trial that changes the winner is tried again at once, and the change holds only
    if that one agrees: one block slowed by a neighbour's burst does not make a run (measured on
    these 2 cores beside a CPU-bound process, 1 trial in 13 picked the slower way). Before its
    first change the winner is the loop's thread. A trial starts only when `core_free` says a core
    is idle for the thread; else the loop's thread runs RUNS[0] blocks and asks again (each trial's
    thread block cost 20 % of its time beside a CPU-bound process). Fed the wall time of each
    period (window to window)."""

    def __init__(self, core_free: Callable[[], bool] = core_free) -> None:
        self._core_free = core_free
        self.on = True  # the next period on the thread
        self._phase = "trial_on"  # "trial_on", "trial_off", "run"
        self._left = BLOCK  # periods left in this phase
        self._sum = 0.0  # [s] this trial block's wall time
        self._mean_on = 0.0  # [s] the trial's thread block, per period
        self._won = False  # the winner so far (True: the thread)
        self._doubt = False  # the last trial wanted a change of winner
        self._run = RUNS[0] // 2  # [blocks] the last run's length
        self._trial()

    def period(self, wall: float) -> None:
        """One control period passed, in `wall` seconds, in the way `on` said."""
        self._sum += wall
        self._left -= 1
        if self._left > 0:
            return
        if self._phase == "trial_on":
            self._mean_on, self._phase, self.on, self._left = self._sum / BLOCK, "trial_off", False, BLOCK
        elif self._phase == "trial_off":
            self._decide(self._mean_on < self._sum / BLOCK)
        else:
            self._trial()
        self._sum = 0.0

    def _trial(self) -> None:
        """A trial's thread block next, or, with no core idle for it, a run in the loop's thread."""
        if self._core_free():
            self.on, self._phase, self._left = True, "trial_on", BLOCK
        else:
            self._won = self._doubt = False
            self.on, self._phase, self._left = False, "run", BLOCK * RUNS[0]

    def _decide(self, won: bool) -> None:
        """A trial's outcome (won: the thread was faster)."""
        if won != self._won and not self._doubt:  # a change: tried again before it holds
            self._doubt = True
            self._trial()
            return
        if won != self._won:
            self._won, self._run = won, RUNS[0]
        elif not self._doubt:
            self._run = min(2 * self._run, RUNS[1])
        self._doubt, self.on, self._phase, self._left = False, self._won, "run", BLOCK * self._run


class LogWorker:
    """Runs submitted items in order, on its own thread inside the windows the loop opens, or at
    once in the loop's thread. `thread`: True always the thread, False never, None the thread while
    it pays (ThreadGate)."""

    def __init__(self, thread: bool | None = None) -> None:
        self._mode = thread
        self._gate = ThreadGate()
        self._items: collections.deque[Callable[[], None]] = collections.deque()
        self._cv = threading.Condition()
        self._window = 0  # windows opened so far; the thread waits for the next one
        self._open = False
        self._end = 0.0  # [s] perf_counter at which the plant step is expected to end
        self._took: dict[object, float] = {}  # [s] each kind of item's last duration on the thread
        self._running = threading.Lock()  # held while an item runs on the thread
        self._error: BaseException | None = None
        self._failed = False  # an item raised: nothing more runs (the run ends with that error)
        self._stop = False
        self._plant_cpu = collections.deque([0.0, 0.0], maxlen=2)  # the last plant steps' CPU time [s]
        self._last_open: float | None = None  # [s] perf_counter at the last window's opening
        self.items_on_thread = 0  # items the thread ran (for the tests: it did run some)
        self._thread: threading.Thread | None = None

    @property
    def threaded(self) -> bool:
        """Whether the items go to the thread now (the loop batches its judge smaller then)."""
        return self._mode is True or (self._mode is None and self._gate.on)

    def submit(self, item: Callable[[], None]) -> None:
        """Queue `item` (after every item queued before it); in the loop's thread, or past
        MAX_BACKLOG, run what waits now."""
        if self._failed:
            return
        self._items.append(item)
        if not self.threaded:
            self._run_queued()
            return
        while len(self._items) > MAX_BACKLOG:
            with self._running:
                self._run_one()
            self._raise()

    @contextmanager
    def window(self) -> Iterator[None]:
        """Around one plant step: on the thread, the items queued run while it lasts."""
        t0 = time.perf_counter()
        if self._mode is None and self._last_open is not None:
            self._gate.period(t0 - self._last_open)  # the period before, in the way it ran
        self._last_open = t0
        if not self.threaded:
            self._run_queued()  # what the thread left when the gate turned it off
            yield
            return
        c0 = time.thread_time()
        with self._cv:
            self._end = t0 + min(self._plant_cpu)
            self._open = True
            self._window += 1
            self._cv.notify()
            if self._thread is None:
                self._thread = threading.Thread(target=self._serve, name="mjspace-log-worker", daemon=True)
                self._thread.start()
        try:
            yield
        finally:
            self._plant_cpu.append(time.thread_time() - c0)
            self._open = False
            with self._running:  # the item under way ends before the loop goes on
                pass
        self._raise()

    def drain(self) -> None:
        """Stop the thread and run what is left here, in order; re-raise the first item's error.
        A second interrupt while this runs still waits for the thread's item under way (at most
        one window's), so that the recorders are closed only after it."""
        with self._cv:
            self._stop = True
            self._cv.notify()
        if self._thread is not None:
            try:
                self._thread.join()
            finally:
                self._thread.join()
        self._run_queued()
        self._items.clear()
        self._raise()

    def _raise(self) -> None:
        if self._error is not None:
            exc, self._error = self._error, None
            raise exc

    def _run_queued(self) -> None:
        while self._items and not self._failed:
            self._run_one()
            self._raise()

    def _run_one(self) -> None:
        item = self._items.popleft()
        try:
            item()
        except BaseException as exc:  # noqa: BLE001 - handed to the loop's thread (_raise)
            self._error, self._failed = exc, True
            self._items.clear()  # the run ends with the error: what came after it is not logged

    def _serve(self) -> None:
        seen = 0
        while True:
            with self._cv:
                while self._window == seen and not self._stop:
                    self._cv.wait()
                if self._stop:
                    return
                seen = self._window
            first = True  # a window's first item starts before the step's end whatever its length
            while self._items and not self._failed:
                with self._running:
                    if not self._open or not self._items:  # the window closed while this thread waited
                        break
                    kind = _kind(self._items[0])
                    t0 = time.perf_counter()
                    if t0 + (0.0 if first else self._took.get(kind, 0.0)) >= self._end:
                        break
                    self._run_one()
                    self._took[kind] = time.perf_counter() - t0
                    self.items_on_thread += 1
                    first = False


def _kind(item: Callable[[], None]) -> object:
    """The function an item calls (a functools.partial's, a bound method's): items of one kind
    take about as long."""
    func = getattr(item, "func", item)
    return getattr(func, "__func__", func)
