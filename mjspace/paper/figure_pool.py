"""The report's figures drawn in two processes: a forked child draws every other one while this
process draws the rest.

Each figure is independent of the others (its own matplotlib figure from the same summaries and
traces), and a forked child starts from this process's memory, matplotlib's state included, so a
figure's PNG is the same bytes whichever process drew it (tests/paper/test_figure_pool.py). Fork
copies the traces for free where another start method would pickle them. This process draws
them all itself where fork is not there (not POSIX), where other threads run (a lock one of them
holds would stay locked in the child), and whatever the child did not report back (it died, or
was stopped after CHILD_TIMEOUT).
"""

from __future__ import annotations

import multiprocessing
import os
import threading
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

__all__ = ["draw_all", "can_fork", "processes_for_figures", "CHILD_TIMEOUT"]

Job = Callable[[Path], Any]


def can_fork() -> bool:
    """Whether a forked child can draw: fork exists and no other thread runs in this process."""
    return "fork" in multiprocessing.get_all_start_methods() and threading.active_count() == 1


def _draw(names: list[str], jobs: Mapping[str, Job], paths: Mapping[str, Path]) -> tuple[dict, dict]:
    made, errors = {}, {}
    for name in names:
        try:
            jobs[name](paths[name])
            made[name] = str(paths[name])
        except Exception as exc:  # noqa: BLE001 - a figure that cannot be drawn is reported, not fatal
            errors[name] = f"{type(exc).__name__}: {exc}"
    return made, errors


def _child(conn: Any, names: list[str], jobs: Mapping[str, Job], paths: Mapping[str, Path]) -> None:
    conn.send(_draw(names, jobs, paths))
    conn.close()


# [s] how long the child may take beyond this process's share: the report's figures take about
# 3 s in all; a child this late is stuck (a lock held at the fork), and is stopped.
CHILD_TIMEOUT = 120.0


def draw_all(
    jobs: Mapping[str, Job], paths: Mapping[str, Path], processes: int = 2, timeout: float = CHILD_TIMEOUT
) -> tuple[dict, dict]:
    """Run every job on its path; returns ({name: path drawn}, {name: why not}) in the jobs' order.
    processes: 1 draws here alone; 2 (or more) forks one child for every other job if it can.
    timeout [s]: the child's share is drawn here if it has not reported that long after ours."""
    names = list(jobs)
    if processes < 2 or len(names) < 2 or not can_fork():
        return _draw(names, jobs, paths)
    theirs, ours = names[0::2], names[1::2]
    ctx = multiprocessing.get_context("fork")
    recv, send = ctx.Pipe(duplex=False)
    child = ctx.Process(target=_child, args=(send, theirs, jobs, paths), daemon=True)
    child.start()
    send.close()  # ours is the child's copy now: EOF on recv once the child has gone
    made, errors = _draw(ours, jobs, paths)
    try:
        if not recv.poll(timeout):
            child.kill()  # stuck: its share is drawn here (SIGKILL: a handler cannot keep it)
            raise EOFError
        their_made, their_errors = recv.recv()
    except (EOFError, OSError):  # the child died or stuck before it reported: draw its share here
        their_made, their_errors = _draw(theirs, jobs, paths)
    finally:
        recv.close()
        child.join()
    made.update(their_made)
    errors.update(their_errors)
    return {n: made[n] for n in names if n in made}, {n: errors[n] for n in names if n in errors}  # jobs' order


def processes_for_figures() -> int:
    """2 where this process may use two CPUs, else 1."""
    try:
        cpus = len(os.sched_getaffinity(0))
    except AttributeError:  # not Linux
        cpus = os.cpu_count() or 1
    return 2 if cpus >= 2 else 1
