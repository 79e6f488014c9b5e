"""Suite-wide: tests marked ``realtime`` (they assert wall-clock timing of real processes, e.g. the
loopback flight's setpoint gaps) run with no other test beside them under pytest-xdist, and tests
marked ``flight`` (a three-process loopback flight: ~1.5 of this project's 2 cores) run with no
other flight beside them (two at once starved both: the agent of one fell out of range, the other
landed after 3 s), while other tests go on.

Every test holds a shared lock on one file of the session's base temp directory for its whole
protocol (module fixtures it sets up included); a realtime test holds it exclusively, so the other
workers wait between their tests while it runs. A flight test also holds a second file's lock
exclusively. Without xdist the locks are never contended.
"""

from __future__ import annotations

import fcntl
import os
import time

import pytest

REALTIME_LOCK_WAIT_S = 600.0  # the longest an exclusive request waits for other workers' current tests
LOCK_POLL_S = 0.05


def _lock_path(config, name: str = "realtime") -> str:
    factory = config._tmp_path_factory  # noqa: SLF001 - pytest's own session-wide temp factory
    base = factory.getbasetemp()
    # under xdist each worker has basetemp <root>/popen-gwN: the lock lives in the shared <root>
    root = base.parent if os.environ.get("PYTEST_XDIST_WORKER") else base
    return str(root / f"{name}.lock")


def _lock_exclusive(fd: int) -> None:
    """flock(LOCK_EX), polled so the wait is bounded (a holder finishes its test first); after
    REALTIME_LOCK_WAIT_S the test runs anyway: its assertions say what they measured."""
    deadline = time.monotonic() + REALTIME_LOCK_WAIT_S
    while True:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            return
        except BlockingIOError:
            if time.monotonic() > deadline:
                return
            time.sleep(LOCK_POLL_S)


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_protocol(item, nextitem):
    exclusive = item.get_closest_marker("realtime") is not None
    flight = item.get_closest_marker("flight") is not None and not exclusive  # realtime excludes all
    fd = os.open(_lock_path(item.config), os.O_RDWR | os.O_CREAT, 0o600)
    fd_flight = os.open(_lock_path(item.config, "flight"), os.O_RDWR | os.O_CREAT, 0o600) if flight else None
    try:
        if exclusive:
            _lock_exclusive(fd)
        else:
            fcntl.flock(fd, fcntl.LOCK_SH)
        if fd_flight is not None:
            _lock_exclusive(fd_flight)
        yield
    finally:
        if fd_flight is not None:
            os.close(fd_flight)
        os.close(fd)  # releases the locks
