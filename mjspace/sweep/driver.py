"""The sweep's driver: hand points to an executor, write each row as it comes, resume, stop cleanly.

    <out>/sweep.toml        the sweep file as given (the last one run into this folder)
    <out>/results.parquet   one row per point (see table.py); parts/ holds rows not yet merged
    <out>/runs/<key>/       each point's run folder (summary.json, timeseries.npz, logs)
    <out>/sessions.jsonl    one line per invocation: executor, workers, points run, wall time

Whatever stops the driver (the end, Ctrl-C, SIGTERM), the points in flight are stopped,
the rows written so far are merged and the session is logged; a rerun skips every point
with a final row. A worker that dies loses only its own point, which is tried once more
and then written as a row with outcome 'error'.
"""

from __future__ import annotations

import json
import signal
import sys
import time
from collections import deque
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from ..scenario.toml_io import scenario_to_toml
from ..sim.validation import FAIL, PASS
from .executors import Completion, Executor
from .point import PointTask, code_version, point_key, run_point, scenario_method
from .spec import SweepPoint, SweepSpec
from .table import ResultsTable

__all__ = ["SweepRun", "run_points", "run_sweep", "tasks_for", "SESSIONS_FILE", "Progress"]

SESSIONS_FILE = "sessions.jsonl"
ATTEMPTS = 2  # a point whose worker died this many times is written as an error row


@dataclass
class SweepRun:
    """What one invocation did."""

    total: int = 0  # points in the sweep
    skipped: int = 0  # already done before this invocation
    ran: int = 0  # rows written by this invocation
    passed: int = 0
    failed: int = 0  # rows whose verdict is FAIL (a failed check, a fault, an error)
    interrupted: bool = False
    wall_s: float = 0.0
    start_s: float = 0.0  # executor start-up [s]
    side: dict[str, Any] = field(default_factory=dict)  # results of side jobs (the paper's Fig. 3)
    rows: list[dict[str, Any]] = field(default_factory=list)  # the rows this invocation wrote
    keys: list[str] = field(default_factory=list)  # every point's key, in sweep order


class _Stop(Exception):
    """SIGTERM, turned into an exception so that the driver's cleanup runs."""


class Progress:
    """One status line on a terminal: done, failed, running, ETA; nothing when not a TTY."""

    def __init__(self, total: int, skipped: int, stream=None, enabled: bool | None = None):
        self.stream = stream or sys.stderr
        self.enabled = self.stream.isatty() if enabled is None else enabled
        self.total, self.skipped, self.t0 = total, skipped, time.perf_counter()
        self._width = 0

    def update(self, ran: int, failed: int, running: int) -> None:
        if not self.enabled:
            return
        el = time.perf_counter() - self.t0
        left = self.total - self.skipped - ran
        eta = f"{_duration(el / ran * left)}" if ran else "?"
        text = (
            f"sweep: {self.skipped + ran}/{self.total} done ({self.skipped} earlier), {failed} FAIL, "
            f"{running} running, {_duration(el)} elapsed, ETA {eta}"
        )
        self.stream.write("\r" + text.ljust(self._width))
        self.stream.flush()
        self._width = len(text)

    def close(self) -> None:
        if self.enabled and self._width:
            self.stream.write("\n")
            self.stream.flush()


def _duration(s: float) -> str:
    s = int(round(s))
    return f"{s // 3600}h{s % 3600 // 60:02d}m" if s >= 3600 else (f"{s // 60}m{s % 60:02d}s" if s >= 60 else f"{s}s")


def tasks_for(
    points: Iterable[SweepPoint],
    out: Path,
    logs: bool = True,
    model_path: str | None = None,
    run_dirs: Callable[[SweepPoint, str], str] | None = None,
    post: str | None = None,
    meta: Callable[[SweepPoint], dict] | None = None,
) -> list[PointTask]:
    """The worker tasks of `points`: resolved scenario, key, run folder (relative to `out`;
    default runs/<key>), the `post` hook and its `meta` data."""
    code = code_version()
    tasks = []
    seen: dict[tuple[str, int], int] = {}
    for p in points:
        toml = scenario_to_toml(p.scenario)
        copy = seen[(toml, p.repeat)] = seen.get((toml, p.repeat), -1) + 1
        key = point_key(toml, code, p.repeat, model_path, copy)
        tasks.append(
            PointTask(
                key=key,
                run_dir=run_dirs(p, key) if run_dirs else f"runs/{key}",
                index=p.index,
                repeat=p.repeat,
                values=dict(p.values),
                scenario_toml=toml,
                out_root=str(out),
                logs=logs,
                model_path=model_path,
                code=code,
                post=post,
                meta=meta(p) if meta else {},
            )
        )
    return tasks


def _lost_row(task: PointTask, why: str) -> dict[str, Any]:
    return {
        "key": task.key,
        "point": task.index,
        "repeat": task.repeat,
        "controller": scenario_method(task.scenario_toml),
        **task.values,
        "outcome": "error",
        "verdict": FAIL,
        "failed_checks": [why],
        "cause": why,
        "code_version": task.code,
        "run_dir": task.run_dir,
    }


def run_points(
    tasks: list[PointTask],
    out: str | Path,
    executor: Executor,
    progress: Progress | None = None,
    side_jobs: dict[str, tuple[Callable, Any]] | None = None,
    log: Callable[[str], None] | None = None,
    on_row: Callable[[dict], None] | None = None,
) -> SweepRun:
    """Run every task without a final row in <out>'s table on `executor`; write each row as it comes.

    `side_jobs` (name -> (fn, arg)) run on the same executor, their results in `SweepRun.side`;
    `on_row(row)` is called as each row is written.
    Returns what was done; on Ctrl-C or SIGTERM returns with `interrupted` set (nothing raised).
    """
    out = Path(out)
    log = log or (lambda msg: None)
    table = ResultsTable(out)
    done = table.done_keys()
    todo = deque(t for t in tasks if t.key not in done)
    res = SweepRun(total=len(tasks), skipped=len(tasks) - len(todo), keys=[t.key for t in tasks])
    progress = progress or Progress(res.total, res.skipped, enabled=False)
    progress.total, progress.skipped = res.total, res.skipped
    side = deque((("side", name), fn, arg) for name, (fn, arg) in (side_jobs or {}).items())
    attempts: dict[str, int] = {}
    t0 = time.perf_counter()
    old_term = None
    try:
        old_term = signal.signal(signal.SIGTERM, _raise_stop)
    except ValueError:  # not the main thread
        pass
    pending: deque[dict] = deque()  # rows received, not yet written

    def write(row: dict) -> None:
        table.append(row)
        res.rows.append(row)
        res.ran += 1
        if row.get("verdict") == PASS:
            res.passed += 1
        else:
            res.failed += 1
        progress.update(res.ran, res.failed, executor.in_flight)
        if on_row is not None:
            on_row(row)

    started = False
    try:
        executor.start()
        started = True
        res.start_s = time.perf_counter() - t0
        _fill(executor, todo, side)
        while todo or side or executor.in_flight:
            for c in executor.poll(timeout=0.5):
                if isinstance(c.tag, tuple) and c.tag[0] == "side":
                    res.side[c.tag[1]] = c.value if c.ok else {"ok": False, "error": c.error}
                    continue
                row = _final_row(c, executor, attempts, todo, log)
                if row is not None:  # (None: to be tried again, back in todo)
                    pending.append(row)
            # the freed workers start their next calls before the rows are written: a worker waited
            # for its table part (13 ms) and the log line (measured: 40 ms between runs in all)
            _fill(executor, todo, side)
            while pending:
                write(pending.popleft())
    except (KeyboardInterrupt, _Stop):
        res.interrupted = True
    finally:
        if old_term is not None:
            signal.signal(signal.SIGTERM, old_term)
        if started:
            executor.close(kill=res.interrupted)
        while pending:  # rows received before an interruption are kept
            write(pending.popleft())
        progress.close()
        table.consolidate()
        res.wall_s = time.perf_counter() - t0
        _log_session(out, executor, res)
    return res


def _fill(executor: Executor, todo: deque, side: deque) -> None:
    """Submit calls while the executor has room: the side jobs first, then the tasks in their order."""
    while (todo or side) and executor.in_flight < executor.capacity:
        if side:
            executor.submit(*side.popleft())
        else:
            t = todo.popleft()
            executor.submit(t, run_point, t)


def _final_row(c: Completion, executor: Executor, attempts: dict[str, int], todo: deque, log) -> dict | None:
    """The row a completion gives, or None when its point goes back in the queue (its worker
    died or was stopped: tried once more, then written as an error row)."""
    task: PointTask = c.tag
    row = c.value if c.ok else None
    stopped = row is not None and row.get("outcome") == "interrupted"  # a signal ended the run
    if stopped and executor.shares_signals:  # the signal was the driver's own
        raise KeyboardInterrupt
    if (c.died or stopped) and attempts.get(task.key, 0) + 1 < ATTEMPTS:
        attempts[task.key] = attempts.get(task.key, 0) + 1
        log(f"point {task.index}: {c.error or 'its worker was stopped'}; trying it again")
        todo.appendleft(task)
        return None
    if row is None or stopped:
        row = _lost_row(task, c.error or "its worker was stopped twice")
    return row


def _raise_stop(signum, frame):
    raise _Stop()


def _log_session(out: Path, executor: Executor, res: SweepRun) -> None:
    entry = {
        "finished": datetime.now(UTC).strftime("%Y-%m-%dT%H:%M:%SZ"),
        **executor.describe(),
        "points": res.total,
        "skipped": res.skipped,
        "ran": res.ran,
        "failed": res.failed,
        "interrupted": res.interrupted,
        "wall_s": round(res.wall_s, 3),
        "start_s": round(res.start_s, 3),
        "code_version": code_version(),
    }
    with open(out / SESSIONS_FILE, "a") as f:
        f.write(json.dumps(entry) + "\n")


def run_sweep(
    spec: SweepSpec,
    out: str | Path,
    executor: Executor,
    logs: bool = True,
    limit: int | None = None,
    progress: Progress | None = None,
    sweep_text: str | None = None,
) -> SweepRun:
    """Run a sweep (its first `limit` points, if given) into `out`."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    if sweep_text is not None:
        (out / "sweep.toml").write_text(sweep_text)
    points = spec.points[:limit] if limit is not None else spec.points
    return run_points(tasks_for(points, out, logs), out, executor, progress)
