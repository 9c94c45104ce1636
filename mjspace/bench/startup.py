"""A run's start-up as a user meets it: ``python -m mjspace run circle`` in a new process, for one
control step, so that nearly all of its wall time is what comes before and after a loop (imports,
the model, the grasp, numba's cached kernels, the summary). Timed two ways, taking turns: with the
grasp kept on disk (mjspace.model.grasp_cache, an entry made by an untimed first call) and with the
grasp solved (``MJSPACE_NO_CACHE=1``). Both read numba's kernel cache, which the bench's own process
has filled before."""

from __future__ import annotations

import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

__all__ = ["startup_times"]


def _run(out: Path, env: dict[str, str]) -> float:
    """Wall time [s] of one short `mjspace run circle` into `out` (RuntimeError if it fails)."""
    cmd = [sys.executable, "-m", "mjspace", "run", "circle", "--duration", "0.01", "--out", str(out)]
    cmd += ["--no-mcap", "--no-rerun", "--overwrite", "--quiet"]
    t0 = time.perf_counter()
    done = subprocess.run(cmd, env=env, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    if done.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd)} exited {done.returncode}: {done.stderr[-500:]}")
    return wall


def startup_times(repeats: int = 3) -> dict:
    """{"startup_s": median wall [s] with the grasp kept, "startup_grasp_solved_s": with it solved,
    "startup_grasp_kept_ratio": solved / kept, "startup_runs": repeats a way}."""
    with tempfile.TemporaryDirectory(prefix="mjspace-bench-startup-") as tmp:
        kept = {**os.environ, "MJSPACE_CACHE_DIR": str(Path(tmp) / "cache")}
        kept.pop("MJSPACE_NO_CACHE", None)
        solved = {**os.environ, "MJSPACE_NO_CACHE": "1"}
        _run(Path(tmp) / "run", kept)  # makes the grasp's entry (and loads every cache once)
        walls: dict[str, list[float]] = {"kept": [], "solved": []}
        for _ in range(repeats):
            for way, env in (("kept", kept), ("solved", solved)):
                walls[way].append(_run(Path(tmp) / "run", env))
    k, s = statistics.median(walls["kept"]), statistics.median(walls["solved"])
    return {"startup_s": k, "startup_grasp_solved_s": s, "startup_grasp_kept_ratio": s / k, "startup_runs": repeats}
