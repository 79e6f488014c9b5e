"""Suite-wide: tests marked ``realtime`` (they assert wall-clock timing of real processes, e.g. the
loopback flight's setpoint gaps) run with no other test beside them under pytest-xdist.

Every test holds a shared lock on one file of the session's base temp directory for its whole
protocol (module fixtures it sets up included); a realtime test holds it exclusively, so the other
workers wait between their tests while it runs. Without xdist the lock is never contended.
"""

from __future__ import annotations

import fcntl
import os
import time

import pytest

REALTIME_LOCK_WAIT_S = 600.0  # the longest an exclusive request waits for other workers' current tests
LOCK_POLL_S = 0.05


def _lock_path(config) -> str:
    factory = config._tmp_path_factory  # noqa: SLF001 - pytest's own session-wide temp factory
    base = factory.getbasetemp()
    # under xdist each worker has basetemp <root>/popen-gwN: the lock lives in the shared <root>
    root = base.parent if os.environ.get("PYTEST_XDIST_WORKER") else base
    return str(root / "realtime.lock")


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_protocol(item, nextitem):
    exclusive = item.get_closest_marker("realtime") is not None
    fd = os.open(_lock_path(item.config), os.O_RDWR | os.O_CREAT, 0o600)
    try:
        if exclusive:
            deadline = time.monotonic() + REALTIME_LOCK_WAIT_S
            while True:  # polled, so the wait is bounded; a shared holder finishes its test first
                try:
                    fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
                    break
                except BlockingIOError:
                    if time.monotonic() > deadline:
                        break  # run anyway: the timing assertions say what they measured
                    time.sleep(LOCK_POLL_S)
        else:
            fcntl.flock(fd, fcntl.LOCK_SH)
        yield
    finally:
        os.close(fd)  # releases the lock
