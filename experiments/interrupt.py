"""SIGINT / SIGTERM as one exception, ``Interrupted``, for the experiment commands.

Inside ``stop_on_signals()`` either signal raises ``Interrupted`` in the main thread at the next
Python bytecode, whatever the command waits on (a pool's pipes, a Dask future, an in-process
trial); inside ``critical()`` (a result being appended to ``--out``) it is deferred to the end of
the block, so a row is written whole or not at all. Outside a ``stop_on_signals()`` block the
default behaviour is untouched: commands of other packages keep their own handlers.
"""

from __future__ import annotations

import signal
import threading
from contextlib import contextmanager
from typing import Iterator

STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)


class Interrupted(KeyboardInterrupt):
    """A stop signal arrived; ``exit_code`` is the shell's convention, 128 + signal number."""

    def __init__(self, signum: int) -> None:
        super().__init__(signal.Signals(signum).name)
        self.signum = int(signum)

    @property
    def signame(self) -> str:
        return signal.Signals(self.signum).name

    @property
    def exit_code(self) -> int:
        return 128 + self.signum


class _State:
    depth = 0  # nesting of critical() blocks
    pending: int | None = None  # a signal that arrived inside one


def _handler(signum: int, frame) -> None:  # noqa: ARG001 - signal handler signature
    if _State.depth:
        _State.pending = signum
        return
    raise Interrupted(signum)


@contextmanager
def stop_on_signals() -> Iterator[None]:
    """Install the handlers for the block (main thread only; elsewhere a no-op)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    old = {s: signal.getsignal(s) for s in STOP_SIGNALS}
    for s in STOP_SIGNALS:
        signal.signal(s, _handler)
    try:
        yield
    finally:
        for s, h in old.items():
            signal.signal(s, h)
        _State.pending = None


@contextmanager
def critical() -> Iterator[None]:
    """Defer a stop signal to the end of the block (keep the block short: it is not interruptible)."""
    _State.depth += 1
    try:
        yield
    finally:
        _State.depth -= 1
        if _State.depth == 0 and _State.pending is not None:
            signum, _State.pending = _State.pending, None
            raise Interrupted(signum)
