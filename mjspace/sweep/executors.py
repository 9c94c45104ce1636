"""Where points run: a local process pool, a Ray cluster, or this process (the paper's --jobs 1).

Each executor runs ``fn(arg)`` for module-level functions and reports completions through
one interface, so the sweep's driver is the same code whatever runs the points:

    ex.start(); ex.capacity              # how many calls may run at once
    ex.submit(tag, fn, arg)              # start one call (when fewer than capacity are running)
    ex.poll(timeout) -> [Completion]     # calls that finished (or whose worker died)
    ex.close(kill=False)                 # kill=True: stop the calls in flight now

A worker that dies (killed, segfault, out of memory) is a Completion with ``died`` set: the
driver knows exactly which call was lost. The pool restarts the dead worker.
"""

from __future__ import annotations

import os
import signal
import traceback
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from ..errors import ConfigError

__all__ = ["Completion", "Executor", "LocalPool", "RayExecutor", "InlineExecutor", "THREAD_ENV"]

# One BLAS thread per worker, so that N workers use N cores.
THREAD_ENV = {"OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}


@dataclass
class Completion:
    tag: Any
    ok: bool  # fn returned (value) or raised (error)
    value: Any = None
    error: str | None = None  # the traceback, or why the worker died
    died: bool = False  # the worker process was lost mid-call


class Executor:
    name = "executor"
    capacity = 1
    # Calls run in the driver's own process, so a Ctrl-C or SIGTERM that ends a run there
    # was meant for the whole sweep.
    shares_signals = False

    def start(self) -> None: ...

    def submit(self, tag: Any, fn: Callable[[Any], Any], arg: Any) -> None:
        raise NotImplementedError

    def poll(self, timeout: float) -> list[Completion]:
        raise NotImplementedError

    @property
    def in_flight(self) -> int:
        raise NotImplementedError

    def close(self, kill: bool = False) -> None: ...

    def describe(self) -> dict[str, Any]:
        return {"executor": self.name, "workers": self.capacity}


# --------------------------------------------------------------------------------------
# this process
# --------------------------------------------------------------------------------------


class InlineExecutor(Executor):
    """Runs each call in this process when polled (no parallelism; tests and --jobs 1)."""

    name = "inline"
    shares_signals = True

    def __init__(self) -> None:
        self._queue: list[tuple[Any, Callable, Any]] = []

    def submit(self, tag: Any, fn: Callable[[Any], Any], arg: Any) -> None:
        self._queue.append((tag, fn, arg))

    def poll(self, timeout: float) -> list[Completion]:
        if not self._queue:
            return []
        tag, fn, arg = self._queue.pop(0)
        try:
            return [Completion(tag, True, fn(arg))]
        except Exception:  # noqa: BLE001 - reported like a worker's failure
            return [Completion(tag, False, error=traceback.format_exc())]

    @property
    def in_flight(self) -> int:
        return len(self._queue)


# --------------------------------------------------------------------------------------
# a local pool of spawned processes, one call at a time each
# --------------------------------------------------------------------------------------


def _worker_main(conn) -> None:
    """A pool worker: run calls from the pipe until it closes. Ctrl-C is the driver's to handle."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    os.environ.update(THREAD_ENV)
    while True:
        try:
            msg = conn.recv()
        except (EOFError, OSError):
            return
        if msg is None:
            return
        fn, arg = msg
        try:
            out: tuple[bool, Any, str | None] = (True, fn(arg), None)
        except BaseException:  # noqa: BLE001 - sent back, the worker lives on
            out = (False, None, traceback.format_exc())
        try:
            conn.send(out)
        except (BrokenPipeError, OSError):
            return


class LocalPool(Executor):
    """`jobs` spawned worker processes on this machine, each running one call at a time."""

    name = "pool"

    def __init__(self, jobs: int):
        if jobs < 1:
            raise ConfigError("--jobs", f"{jobs} is not a positive integer", ">= 1")
        self.capacity = int(jobs)
        self._workers: list[dict[str, Any]] = []
        self._ctx: Any = None  # the spawn context, made in start()

    def _spawn(self) -> dict[str, Any]:
        parent, child = self._ctx.Pipe()
        saved = {k: os.environ.get(k) for k in THREAD_ENV}
        os.environ.update(THREAD_ENV)  # before the child's interpreter starts (numpy reads them at import)
        try:
            proc = self._ctx.Process(target=_worker_main, args=(child,), daemon=True)
            proc.start()
        finally:
            for k, v in saved.items():
                if v is None:
                    os.environ.pop(k, None)
                else:
                    os.environ[k] = v
        child.close()
        return {"proc": proc, "conn": parent, "tag": None, "busy": False}

    def start(self) -> None:
        import multiprocessing as mp

        self._ctx = mp.get_context("spawn")
        self._workers = [self._spawn() for _ in range(self.capacity)]

    def submit(self, tag: Any, fn: Callable[[Any], Any], arg: Any) -> None:
        i = next(i for i, w in enumerate(self._workers) if not w["busy"])
        try:
            self._workers[i]["conn"].send((fn, arg))
        except (BrokenPipeError, OSError):  # the idle worker had died: replace it
            self._workers[i]["conn"].close()
            self._workers[i] = self._spawn()
            self._workers[i]["conn"].send((fn, arg))
        self._workers[i]["tag"], self._workers[i]["busy"] = tag, True

    @property
    def in_flight(self) -> int:
        return sum(w["busy"] for w in self._workers)

    def poll(self, timeout: float) -> list[Completion]:
        from multiprocessing.connection import wait

        busy = [w for w in self._workers if w["busy"]]
        if not busy:
            return []
        handles = {}
        for w in busy:
            handles[w["conn"]] = w
            handles[w["proc"].sentinel] = w
        ready = wait(list(handles), timeout)
        done: list[Completion] = []
        for w in {id(handles[h]): handles[h] for h in ready}.values():
            try:
                ok, value, err = w["conn"].recv() if w["conn"].poll() else (None, None, None)
            except (EOFError, OSError):
                ok = None
            if ok is None:  # no answer and the process is gone: it died mid-call
                w["proc"].join(timeout=1.0)
                code = w["proc"].exitcode
                done.append(Completion(w["tag"], False, error=f"worker process died (exit code {code})", died=True))
                w["conn"].close()
                self._workers[self._workers.index(w)] = self._spawn()
                continue
            done.append(Completion(w["tag"], bool(ok), value, err))
            w["tag"], w["busy"] = None, False
        return done

    def close(self, kill: bool = False) -> None:
        for w in self._workers:
            try:
                if kill:
                    w["proc"].terminate()  # SIGTERM: a running point ends "interrupted", its logs closed
                    w["conn"].close()  # its answer is not wanted: it exits on the closed pipe
                else:
                    w["conn"].send(None)
            except (BrokenPipeError, OSError):
                pass
        for w in self._workers:
            w["proc"].join(timeout=5.0 if kill else 30.0)
            if w["proc"].is_alive():
                w["proc"].kill()
                w["proc"].join(timeout=5.0)
            w["conn"].close()
        self._workers = []

    def describe(self) -> dict[str, Any]:
        return {"executor": "pool", "workers": self.capacity}


# --------------------------------------------------------------------------------------
# Ray
# --------------------------------------------------------------------------------------


def _ray_call(fn, arg):
    return fn(arg)


class RayExecutor(Executor):
    """Calls as Ray tasks (one CPU each). `address` None starts a local Ray instance with
    `num_cpus` CPUs; "auto" or "HOST:PORT" joins a running cluster; "ray://HOST:10001"
    connects as a Ray client. `jobs` caps the calls in flight (default: the cluster's CPUs)."""

    name = "ray"

    def __init__(self, address: str | None = None, num_cpus: int | None = None, jobs: int | None = None):
        self.address, self.num_cpus, self.jobs = address, num_cpus, jobs
        self._refs: dict[Any, Any] = {}
        self._owned = False
        self._ray: Any = None  # the ray module, imported in start()

    def start(self) -> None:
        try:
            import ray
        except ImportError:
            raise ConfigError("--ray", "Ray is not installed", 'pip install -e ".[ray]"') from None
        self._ray = ray
        if not ray.is_initialized():
            kw: dict[str, Any] = {
                "include_dashboard": False,
                "log_to_driver": False,
                "runtime_env": {"env_vars": dict(THREAD_ENV)},
            }
            if self.address is None:
                kw["num_cpus"] = self.num_cpus or os.cpu_count() or 1
                # Ray starts its workers 15 nicer than the driver by default; on a machine shared
                # with other work that starves them (measured: a 1 s run took minutes at load 20),
                # so a local instance runs them at the driver's priority, as the pool's workers are.
                os.environ.setdefault("RAY_worker_niceness", "0")
            try:
                ray.init(address=self.address, **kw)
            except (ConnectionError, ValueError, RuntimeError) as exc:
                raise ConfigError(
                    "--ray",
                    f"cannot connect to Ray at {self.address!r}: {exc}",
                    "a running cluster's address (auto, HOST:6379 or ray://HOST:10001)",
                ) from None
            self._owned = True
        cpus = int(ray.cluster_resources().get("CPU", 1))
        self.capacity = max(1, min(cpus, self.jobs) if self.jobs else cpus)
        # max_retries=0: a lost worker is reported to the driver, which retries it like the pool's
        self._remote = ray.remote(num_cpus=1, max_retries=0)(_ray_call)

    def submit(self, tag: Any, fn: Callable[[Any], Any], arg: Any) -> None:
        self._refs[self._remote.remote(fn, arg)] = tag

    @property
    def in_flight(self) -> int:
        return len(self._refs)

    def poll(self, timeout: float) -> list[Completion]:
        ray = self._ray
        if not self._refs:
            return []
        ready, rest = ray.wait(list(self._refs), num_returns=1, timeout=timeout)
        if ready and rest:  # and whatever else has finished by now
            ready += ray.wait(rest, num_returns=len(rest), timeout=0)[0]
        done = []
        for ref in ready:
            tag = self._refs.pop(ref)
            try:
                done.append(Completion(tag, True, ray.get(ref)))
            except ray.exceptions.RayTaskError as exc:  # fn raised
                done.append(Completion(tag, False, error=str(exc)))
            except ray.exceptions.RayError as exc:  # the worker or its node was lost
                done.append(Completion(tag, False, error=f"Ray worker lost: {type(exc).__name__}: {exc}", died=True))
        return done

    def close(self, kill: bool = False) -> None:
        ray = self._ray
        if ray is None:
            return
        if kill:
            for ref in list(self._refs):
                try:
                    ray.cancel(ref, force=True)
                except Exception:  # noqa: BLE001 - already finished or gone
                    pass
        self._refs.clear()
        if self._owned:
            ray.shutdown()
            self._owned = False

    def describe(self) -> dict[str, Any]:
        return {"executor": "ray", "workers": self.capacity, "address": self.address or "local"}
