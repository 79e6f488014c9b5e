"""A fixed-rate loop that measures and reports overruns (openpilot ``Ratekeeper`` habit).

``RateLoop(rate_hz).wait()`` sleeps until the next deadline ``t0 + k / rate_hz`` (monotonic
clock). When the step before it ran past its deadline the frame is an overrun: it is counted, the
lateness recorded, and, if the loop fell a whole period or more behind, the schedule restarts
from now (missed frames are skipped, never bunched). Overruns are logged at most once per
``log_interval_s``. ``run(step, ...)`` wraps the usual ``while`` loop with a stop event, an
optional duration and an optional ``after_step`` (e.g. ``common.realtime.GcPacer.after_cycle``:
the work a cycle's output must not wait for, done in the slack before the next one).
"""

from __future__ import annotations

import logging
import threading
import time
from dataclasses import dataclass
from typing import Callable

log = logging.getLogger(__name__)

DEFAULT_LOG_INTERVAL_S = 5.0


@dataclass(frozen=True)
class RateStats:
    """frames: completed waits; overruns: frames whose step missed its deadline; skipped:
    deadlines dropped after falling a period behind; max_lateness_s: worst overrun (s);
    rate_hz: frames per second since the first wait."""

    frames: int
    overruns: int
    skipped: int
    max_lateness_s: float
    rate_hz: float

    def as_dict(self) -> dict[str, float]:
        return {
            "frames": self.frames,
            "overruns": self.overruns,
            "skipped": self.skipped,
            "max_lateness_s": self.max_lateness_s,
            "rate_hz": self.rate_hz,
        }


class RateLoop:
    """Keeps a loop at ``rate_hz`` (Hz) on a monotonic ``clock`` (s); ``sleep`` is injectable."""

    def __init__(
        self,
        rate_hz: float,
        name: str = "loop",
        *,
        clock: Callable[[], float] = time.monotonic,
        sleep: Callable[[float], None] = time.sleep,
        log_interval_s: float = DEFAULT_LOG_INTERVAL_S,
    ):
        if not rate_hz > 0:
            raise ValueError(f"rate_hz must be positive, got {rate_hz}")
        self.rate_hz = float(rate_hz)
        self.period_s = 1.0 / self.rate_hz
        self.name = name
        self._clock = clock
        self._sleep = sleep
        self._log_interval_s = log_interval_s
        self._start: float | None = None
        self._next: float | None = None
        self.frames = 0
        self.overruns = 0
        self.skipped = 0
        self.max_lateness_s = 0.0
        self._last_log = -float("inf")
        self._overruns_logged = 0

    def start(self) -> None:
        """Start the schedule now (called by the first ``wait`` if not called before)."""
        self._start = self._clock()
        self._next = self._start + self.period_s

    def wait(self) -> bool:
        """Sleep until the next deadline. Returns True if this frame overran (no sleep)."""
        if self._next is None:
            self.start()
        now = self._clock()
        remaining = self._next - now
        overran = remaining < 0.0
        if overran:
            lateness = -remaining
            self.overruns += 1
            self.max_lateness_s = max(self.max_lateness_s, lateness)
            if lateness >= self.period_s:
                missed = int(lateness // self.period_s)
                self.skipped += missed
                self._next = now + self.period_s
            else:
                self._next += self.period_s
            self._maybe_log(now, lateness)
        else:
            self._sleep(remaining)
            self._next += self.period_s
        self.frames += 1
        return overran

    def _maybe_log(self, now: float, lateness: float) -> None:
        if now - self._last_log >= self._log_interval_s:
            n = self.overruns - self._overruns_logged
            log.warning(
                "%s: %d overrun(s) at %.0f Hz in the last %.0f s (latest %.1f ms late, %d in total)",
                self.name, n, self.rate_hz, self._log_interval_s, lateness * 1e3, self.overruns,
            )
            self._last_log, self._overruns_logged = now, self.overruns

    def stats(self) -> RateStats:
        elapsed = (self._clock() - self._start) if self._start is not None else 0.0
        rate = self.frames / elapsed if elapsed > 0 else 0.0
        return RateStats(self.frames, self.overruns, self.skipped, self.max_lateness_s, rate)

    def run(
        self,
        step: Callable[[], bool | None],
        stop: threading.Event | None = None,
        duration_s: float | None = None,
        after_step: Callable[[], object] | None = None,
    ) -> RateStats:
        """Call ``step()`` once per period until ``stop`` is set, ``duration_s`` (s) has passed or
        ``step`` returns False; ``after_step()`` after each step that did not end the loop."""
        self.start()
        end = None if duration_s is None else self._start + duration_s
        while not (stop is not None and stop.is_set()):
            if step() is False:
                break
            if end is not None and self._clock() >= end:
                break
            if after_step is not None:
                after_step()
            self.wait()
        return self.stats()
