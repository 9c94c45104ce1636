"""Signals during a run: SIGTERM as an interrupt, and Ctrl-C / SIGTERM deferred to a step boundary."""

from __future__ import annotations

import signal
from collections.abc import Callable, Iterator
from contextlib import contextmanager

__all__ = ["Terminated", "sigterm_interrupts", "interrupts_between_steps"]


class Terminated(KeyboardInterrupt):
    """SIGTERM turned into an interrupt, so the finally blocks run (see sigterm_interrupts)."""


@contextmanager
def sigterm_interrupts() -> Iterator[None]:
    """Within the block, SIGTERM raises :class:`Terminated` (a KeyboardInterrupt) in the main thread."""

    def _raise(signum: int, frame: object) -> None:
        raise Terminated()

    try:
        old = signal.signal(signal.SIGTERM, _raise)
    except ValueError:  # not the main thread: leave signals alone
        yield
        return
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, old)


def _interrupt(signum: int) -> KeyboardInterrupt:
    return Terminated() if signum == signal.SIGTERM else KeyboardInterrupt()


@contextmanager
def interrupts_between_steps() -> Iterator[Callable[[], None]]:
    """Within the block, SIGTERM and Ctrl-C end the run at the next step boundary: the block
    calls the yielded function between steps, which raises the interrupt if one came. So a
    step is either in the trace, the summary and the logs, or in none of them. A second
    signal interrupts at once (a step stuck in a solver can still be stopped)."""
    pending: list[int] = []

    def _defer(signum: int, frame: object) -> None:
        if pending:
            raise _interrupt(signum)
        pending.append(signum)

    def check() -> None:
        if pending:
            raise _interrupt(pending[0])

    try:
        old = {s: signal.signal(s, _defer) for s in (signal.SIGTERM, signal.SIGINT)}
    except ValueError:  # not the main thread: leave signals alone
        yield lambda: None
        return
    try:
        yield check
    finally:
        for s, h in old.items():
            signal.signal(s, h)
