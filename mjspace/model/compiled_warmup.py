"""The first compile of the controller's kernels in two processes, where numba's cache is still cold.

numba compiles each kernel once and keeps it in its on-disk cache (:mod:`.compiled_kernels`). The
first warm-up took about 45 s on the AVX2 machine, 28 s of it ``chain_terms_packed`` with the
kernels it calls. Where no warm-up has finished yet for this code, this numba and this environment
(a record in mjspace's cache folder, ``kernels/``: :mod:`.disk_cache`), the warm-up of
:class:`~.compiled_evaluator.CompiledChainEvaluator` starts a helper process that compiles
``chain_terms_packed`` into numba's cache while it compiles the other kernels itself, waits for
the helper, then loads that kernel from the cache. Measured: the two halves took 20.8 s and
28.4 s side by side, 29.3 s of wall against about 45 s one after the other; a first
``mjspace run circle --duration 1`` on an emptied cache, 4 pairs taking turns, median 33.5 s
against 38.8 s without the helper (the rest of a first run: imports, the grasp, the control
layer's kernels).

Both processes compile ``chain_state`` (the terms call it). numba writes each cache file to a
temporary file and renames it into place, so the last writer leaves a whole entry of the same
kernel. If the helper fails or is not allowed, the warm-up compiles the terms kernel itself, as
it did before. ``MJSPACE_NO_CACHE=1`` (no record can be kept) never starts a helper.
"""

from __future__ import annotations

import functools
import hashlib
import json
import os
import subprocess
import sys
from pathlib import Path

import numba
import numpy as np

from .disk_cache import cache_root, cpu_features

__all__ = ["start_helper", "join_helper", "mark_warm", "record_path", "HELPER_TIMEOUT"]

HELPER_TIMEOUT = 900.0  # [s] the helper's compile takes about 30 s; one that hangs is stopped
# the helper's command: this module run as a script (tests replace it)
HELPER_COMMAND = [sys.executable, "-m", "mjspace.model.compiled_warmup"]


@functools.cache
def _key() -> str:
    """What numba's cache of these kernels depends on: numba's and Python's versions, the
    environment (numba keeps the cache of an installed package beside its sources, per venv, or in
    NUMBA_CACHE_DIR), the kernels' source files (path and bytes) and the CPU's features."""
    from . import compiled_evaluator, compiled_kernels, compiled_packing, compiled_terms

    h = hashlib.sha256()
    for mod in (compiled_kernels, compiled_packing, compiled_terms, compiled_evaluator):
        path = Path(mod.__file__ or "")
        h.update(str(path.resolve()).encode() + path.read_bytes())
    env = [numba.__version__, sys.version, sys.prefix, os.environ.get("NUMBA_CACHE_DIR"), cpu_features()]
    h.update(json.dumps(env).encode())
    return h.hexdigest()


def record_path() -> Path | None:
    """The file that says a warm-up finished for this code and environment (None: no cache folder)."""
    root = cache_root()
    return None if root is None else root / "kernels" / f"{_key()}.done"


def start_helper() -> subprocess.Popen | None:
    """The helper process compiling the terms kernel, started if no warm-up has finished here yet
    (None when one has, when no record can be kept, or when the process cannot be started)."""
    path = record_path()
    if path is None or path.exists():
        return None
    try:
        return subprocess.Popen(HELPER_COMMAND, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    except OSError:
        return None


def join_helper(helper: subprocess.Popen | None) -> None:
    """Wait for the helper to end (stopping it after HELPER_TIMEOUT); whatever it left undone, the
    warm-up compiles itself."""
    if helper is None:
        return
    try:
        helper.wait(timeout=HELPER_TIMEOUT)
    except subprocess.TimeoutExpired:
        helper.kill()
        helper.wait()


def mark_warm() -> None:
    """Record that a warm-up finished here (once; skipped where the folder cannot be written)."""
    path = record_path()
    if path is None or path.exists():
        return
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        path.touch()
    except OSError:
        return


def _compile_terms() -> None:
    """The helper's work: the terms kernel with a run's argument types, for the paper's robot (the
    types are those of any robot's: arrays of fixed dimensions, the same constants' tuple)."""
    from ..robot.description import paper_robot
    from .compiled_evaluator import CompiledChainEvaluator
    from .kinematics import ChainModel
    from .momentum import MomentumModel

    chain = ChainModel(paper_robot())
    CompiledChainEvaluator(chain, MomentumModel(chain), np.full(chain.n, 0.5), warm=False).warm_terms()


if __name__ == "__main__":
    _compile_terms()
