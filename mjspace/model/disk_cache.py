"""mjspace's own cache folder, and what the last digits of a computation here follow.

Two users: :mod:`.grasp_cache` (the grasp solver's results, ``grasps/``) and :mod:`.compiled_warmup`
(the record that numba's kernels were compiled, ``kernels/``). The folder is
``$MJSPACE_CACHE_DIR`` if set, else ``$XDG_CACHE_HOME/mjspace`` (default ``~/.cache/mjspace``);
``MJSPACE_NO_CACHE=1`` turns both uses off. Deleting it is always safe.
"""

from __future__ import annotations

import os
from pathlib import Path

__all__ = ["cache_root", "cpu_features"]


def cache_root() -> Path | None:
    """The folder, or None when ``MJSPACE_NO_CACHE`` is set (to anything but "" or "0") or no folder
    can be named (no cache variable set and no home directory)."""
    if os.environ.get("MJSPACE_NO_CACHE", "") not in ("", "0"):
        return None
    root = os.environ.get("MJSPACE_CACHE_DIR")
    if root:
        return Path(root)
    xdg = os.environ.get("XDG_CACHE_HOME")
    if not xdg:
        try:
            xdg = str(Path.home() / ".cache")
        except (RuntimeError, KeyError):  # no home directory to be found: no cache
            return None
    return Path(xdg) / "mjspace"


def cpu_features() -> list[str]:
    """The CPU features numpy dispatches on here, sorted (OpenBLAS's and numba's code follow the same
    CPU); empty where numpy's private module that lists them is missing."""
    try:
        from numpy._core._multiarray_umath import __cpu_features__ as has
    except ImportError:
        return []
    return sorted(k for k, on in has.items() if on)
