"""Progress bars for the commands that take longer than a few seconds (tqdm).

A bar is drawn on stderr only when it is a terminal and the caller wants it (``--quiet``
turns it off); otherwise every call is a no-op, so logs and pipes stay clean.
"""

from __future__ import annotations

import sys
from typing import Any

__all__ = ["progress_bar"]


def progress_bar(total: int | None, desc: str, unit: str = "it", enabled: bool = True) -> Any:
    """A tqdm bar on stderr, disabled unless ``enabled`` and stderr is a terminal."""
    from tqdm import tqdm

    class Bar(tqdm):
        # No monitor thread (tqdm's, for bars that stall): a process with a bar stays single-threaded,
        # so `mjspace paper` may fork to draw its figures (mjspace/paper/figure_pool.py).
        monitor_interval = 0

    return Bar(
        total=total,
        desc=desc,
        unit=unit,
        file=sys.stderr,
        leave=False,
        dynamic_ncols=True,
        mininterval=0.25,
        disable=not (enabled and sys.stderr.isatty()),
    )
