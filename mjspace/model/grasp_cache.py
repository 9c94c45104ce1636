"""The grasp solver's results kept on disk, so that a run starts without solving its grasp again.

:func:`mjspace.model.ik.grasp_configuration` takes about 2 s a pose for the paper's robot (129
seeds an arm, 456 steps), more than a 2 s run's loop; its result depends only on its inputs, on the
code that computes it and on the floating-point libraries under numpy. An entry is kept under a
key made of all of these: the robot's fingerprint, the target pose and solver settings exactly
(float reprs), the source bytes of the modules whose arithmetic makes the result, numpy's version,
its BLAS and LAPACK (name, version and OpenBLAS's runtime configuration, which names the kernel
chosen for the CPU), ``OPENBLAS_CORETYPE`` and the CPU features numpy dispatches on. An entry
read back is therefore the solver's result here bit for bit, as numba's kernel cache is its
compiled code (tests/model/test_grasp_cache.py).

Where: ``grasps/`` in mjspace's cache folder (:mod:`.disk_cache`: default ``~/.cache/mjspace``), one
small ``.npz`` file an entry; ``MJSPACE_NO_CACHE=1`` turns it off. An entry that
cannot be read is solved again and rewritten; a folder that cannot be written is skipped, and the
run goes on.
"""

from __future__ import annotations

import functools
import hashlib
import json
import os
import tempfile
import zipfile
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from .disk_cache import cache_root, cpu_features

__all__ = ["cache_dir", "load", "store", "entry_key"]

# each arm's minima: a list of (theta (n_k,) [rad], pose residual), or the reason it has none
Minima = list


def cache_dir() -> Path | None:
    """The folder the grasp entries go to (disk_cache.cache_root()/grasps), or None: no cache."""
    root = cache_root()
    return None if root is None else root / "grasps"


@functools.cache
def _environment() -> str:
    """What, besides the inputs, the solver's last digits follow: its code and numpy's arithmetic."""
    from . import grasp, ik, kinematics, lie

    h = hashlib.sha256()
    for mod in (ik, kinematics, grasp, lie):
        h.update(Path(mod.__file__ or "").read_bytes())
    config: Any = np.show_config(mode="dicts")
    deps = config.get("Build Dependencies", {})
    fields = ("name", "version", "openblas configuration")
    libs = {k: {f: deps.get(k, {}).get(f) for f in fields} for k in ("blas", "lapack")}
    h.update(json.dumps([np.__version__, libs, os.environ.get("OPENBLAS_CORETYPE"), cpu_features()]).encode())
    return h.hexdigest()


def entry_key(
    robot_fingerprint: str,
    target_pos: npt.ArrayLike,
    target_quat: npt.ArrayLike,
    n_seeds: int,
    iters: int,
    seed: int,
) -> str:
    """The entry's name: sha256 of the inputs (exact float reprs) and of :func:`_environment`."""
    pos, quat = (np.ravel(np.asarray(v, float)).tolist() for v in (target_pos, target_quat))
    inputs = [robot_fingerprint, [repr(x) for x in pos], [repr(x) for x in quat]]
    text = json.dumps([inputs, int(n_seeds), int(iters), int(seed), _environment()])
    return hashlib.sha256(text.encode()).hexdigest()


def load(key: str, arm_joints: list[int]) -> list[Minima | str] | None:
    """The entry `key` (per arm: its minima, or the message of why it has none), None if absent,
    unreadable or not shaped for arms of `arm_joints` joints."""
    root = cache_dir()
    if root is None:
        return None
    try:
        with np.load(root / f"{key}.npz", allow_pickle=False) as f:
            out: list[Minima | str] = []
            for k, nj in enumerate(arm_joints):
                if f"error_{k}" in f.files:
                    out.append(str(f[f"error_{k}"]))
                    continue
                th, res = f[f"theta_{k}"], f[f"residual_{k}"]
                if th.ndim != 2 or th.shape[1] != nj or res.shape != (th.shape[0],) or not np.isfinite(th).all():
                    return None
                out.append([(th[i].copy(), float(res[i])) for i in range(th.shape[0])])
            return out
    except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile):  # a damaged or partial file
        return None


def store(key: str, arms: list[Minima | str]) -> None:
    """Write the entry `key` (atomically: a reader sees the whole file or none); a folder that
    cannot be written is skipped."""
    root = cache_dir()
    if root is None:
        return
    arrays: dict[str, np.ndarray] = {}
    for k, minima in enumerate(arms):
        if isinstance(minima, str):
            arrays[f"error_{k}"] = np.array(minima)
        else:
            arrays[f"theta_{k}"] = np.array([th for th, _ in minima], dtype=float)
            arrays[f"residual_{k}"] = np.array([r for _, r in minima], dtype=float)
    try:
        root.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=root, suffix=".tmp")
        try:
            with os.fdopen(fd, "wb") as f:
                np.savez(f, **arrays)  # type: ignore[arg-type]  # (numpy's stub types the keywords as bool)
            os.replace(tmp, root / f"{key}.npz")
        finally:
            if os.path.exists(tmp):
                os.unlink(tmp)
    except OSError:
        return
