"""The loop's bookkeeping on a second thread, while the plant steps in C.

MuJoCo releases the GIL inside ``mj_step``, so for the ~1 ms of a control period's physics the
interpreter is free. The loop hands its bookkeeping (the work that only reads copies: the
clearance figures, the analytical model's judgement, the trace rows, the recorders) to a
:class:`LogWorker` as items, callables run one at a time in the order they came; the worker
runs them only inside a *window* the loop opens around each plant step, and starts none
after the window's deadline (an estimate of when ``mj_step`` returns, from the last plant
steps), so the loop's own Python code never waits for it by more than the item under way.
Items never run beside the loop's Python code but for the plant step's few lines around
``mj_step`` (they touch neither the plant nor anything the items read), and the first error
an item raises comes out of the loop at the next window's end or at :meth:`LogWorker.drain`.
The same code runs in the same order as it would inline: the results are bit for bit those
of a run without the worker.

The thread pays off only where a core is free for it (:func:`core_free`), for a logged run (the
recorders are most of the bookkeeping). On a machine whose cores are all taken it loses: measured
on these 2 cores at a load of 2.6 to 3, the circle with both logs ran at a real-time factor of 4.32
with the thread and 4.56 without, side by side (and at a load of 4 to 5 as often faster as slower,
with 10 % more process CPU for the thread's handoffs, medians of 8 pairs); so the loop uses it for runs with recorders
when a core is free, and runs without recorders (the paper's and a sweep's, two processes to two
cores) keep the bookkeeping in the loop's thread (``threaded=False``).
"""

from __future__ import annotations

import collections
import os
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager

__all__ = ["LogWorker", "WINDOW_SHARE", "MAX_BACKLOG", "core_free"]

# A window closes for new items after this share of the shortest of the last two plant steps: an
# item started near its end (up to ~0.2 ms) still ends before the plant step does.
WINDOW_SHARE = 0.75
# Items waiting beyond this many (a machine too busy to give the worker its core): the loop runs
# the oldest itself, so a run's memory and its logs' lag stay bounded (~40 control steps).
MAX_BACKLOG = 200


def core_free() -> bool:
    """Whether the machine has a core to spare for the log worker's thread: the 1-minute load
    average at least one below the number of cores (False where the OS gives no load average)."""
    try:
        load = os.getloadavg()[0]
    except OSError:
        return False
    return load <= (os.cpu_count() or 1) - 1


class LogWorker:
    """Runs submitted items in order on its own thread, inside the windows the loop opens;
    `threaded` False: each item at once, in the loop's thread (no thread, no windows)."""

    def __init__(self, threaded: bool = True) -> None:
        self.threaded = threaded
        self._items: collections.deque[Callable[[], None]] = collections.deque()
        self._cv = threading.Condition()
        self._window = 0  # windows opened so far; the thread waits for the next one
        self._open = False
        self._deadline = 0.0  # [s] perf_counter after which the window starts no item
        self._running = threading.Lock()  # held while an item runs
        self._error: BaseException | None = None
        self._failed = False  # an item raised: nothing more runs (the run ends with that error)
        self._stop = False
        self._durations = collections.deque([0.0, 0.0], maxlen=2)  # the last plant steps [s]
        self._thread = threading.Thread(target=self._serve, name="mjspace-log-worker", daemon=True)
        if threaded:
            self._thread.start()

    def submit(self, item: Callable[[], None]) -> None:
        """Queue `item` (after every item queued before it); past MAX_BACKLOG, run the oldest now."""
        if self._failed:
            return
        self._items.append(item)
        if not self.threaded:
            self._run_one()
            self._raise()
            return
        while len(self._items) > MAX_BACKLOG:
            with self._running:
                self._run_one()
            self._raise()

    @contextmanager
    def window(self) -> Iterator[None]:
        """Around one plant step: the worker runs items while it lasts (until the estimated end)."""
        if not self.threaded:
            yield
            return
        t0 = time.perf_counter()
        with self._cv:
            self._deadline = t0 + WINDOW_SHARE * min(self._durations)
            self._open = True
            self._window += 1
            self._cv.notify()
        try:
            yield
        finally:
            if not self._running.locked():  # else the step's end may have waited for the item's GIL
                self._durations.append(time.perf_counter() - t0)
            self._open = False
            with self._running:  # the item under way ends before the loop goes on
                pass
        self._raise()

    def drain(self) -> None:
        """Stop the thread and run what is left here, in order; re-raise the first item's error."""
        with self._cv:
            self._stop = True
            self._cv.notify()
        if self.threaded:
            self._thread.join()
        if not self._failed:
            while self._items:
                self._run_one()
                self._raise()
        self._items.clear()
        self._raise()

    def _raise(self) -> None:
        if self._error is not None:
            exc, self._error = self._error, None
            raise exc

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
            while self._items and not self._failed and time.perf_counter() < self._deadline:
                with self._running:
                    if not self._open or not self._items:  # the window closed while this thread waited
                        break
                    self._run_one()
