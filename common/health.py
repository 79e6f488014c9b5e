"""Health of one input stream (openpilot ``SubMaster`` habit): alive, at rate, valid, age.

``StreamMonitor`` is what every input of a node keeps, whatever carries it: a Zenoh subscription
(``common.transport.Subscription`` holds one), a serial encoder board, a MAVLink stream.
``record(now, ...)`` for each good message, ``reject(what)`` for each rejected one; ``health(now)``
gives an ``InputHealth`` snapshot. Ages and rates use the receiver's monotonic clock (s), so they
do not depend on the sender's clock. ``common.node.InputSet`` views several inputs at once.

Definitions (``SubscriptionPolicy``):

- alive: the newest good message is younger than ``alive_periods / rate_hz`` (``irregular_alive_s``
  for topics with rate 0);
- warm: the first good message is at least ``rate_window_s`` old (the rate is measurable);
- at_rate: warm and the average rate over ``rate_window_s`` is within ``rate_tolerance`` of nominal;
- sender_valid: the newest message's own ``valid`` flag; seq_ok: its sequence number rose;
- valid: alive, at rate, sender_valid and seq_ok.
"""

from __future__ import annotations

import collections
import threading
import time
from dataclasses import dataclass
from typing import Callable

from pydantic import Field

from common.config import StrictModel

Clock = Callable[[], float]

MAX_COUNTER = 2**63 - 1
"""Counters are clamped here (they travel in ``AgentStatus`` as int64)."""


class SubscriptionPolicy(StrictModel):
    """When an input's data counts as alive, at rate and acceptable (every number finite)."""

    alive_periods: float = Field(5.0, gt=0.0, le=1000.0, description="alive while age < alive_periods / rate_hz")
    rate_tolerance: float = Field(0.1, gt=0.0, lt=1.0, description="at rate within +-this fraction of rate_hz")
    rate_window_s: float = Field(1.0, gt=0.0, le=60.0, description="window of the average-rate measurement (s)")
    irregular_alive_s: float = Field(2.0, gt=0.0, le=3600.0, description="alive timeout for topics with rate_hz 0 (s)")
    log_interval_s: float = Field(5.0, gt=0.0, le=3600.0, description="at most one rejection log line per interval (s)")
    max_stamp_future_s: float = Field(
        0.25, gt=0.0, le=60.0,
        description="a message stamped further ahead of the receiver's wall clock is rejected (s; clock offset "
                    "between robots + jitter; chrony keeps it to ms)")
    max_stamp_age_s: float = Field(
        5.0, gt=0.0, le=3600.0, description="a message stamped further in the past is rejected (s)")
    max_seq_jump: int = Field(
        1_000_000, gt=0, le=2**62,
        description="a sequence number further ahead than this is counted as a seq error, not as lost messages")


@dataclass(frozen=True)
class InputHealth:
    """A snapshot of one input. age_s: since the newest good message (s, inf if none);
    rate_hz: measured average rate (Hz); warm: the rate window is full."""

    alive: bool
    at_rate: bool
    sender_valid: bool
    seq_ok: bool
    age_s: float
    rate_hz: float
    warm: bool = False

    @property
    def valid(self) -> bool:
        return self.alive and self.at_rate and self.sender_valid and self.seq_ok

    def summary(self) -> str:
        """Short text for logs and ``AgentStatus.notes``: 'ok' or the failing checks."""
        bad = [name for name, ok in (("dead", self.alive), ("off-rate", self.at_rate),
                                     ("sender-invalid", self.sender_valid), ("seq", self.seq_ok)) if not ok]
        return "ok" if not bad else ",".join(bad)


class StreamMonitor:
    """Receive times, rate, validity and counters of one stream. Thread-safe.

    rate_hz: nominal rate (Hz; 0 = irregular); clock: monotonic seconds.
    """

    def __init__(self, rate_hz: float, policy: SubscriptionPolicy | None = None, clock: Clock = time.monotonic):
        if not rate_hz >= 0.0 or rate_hz == float("inf"):
            raise ValueError(f"rate_hz must be finite and >= 0, got {rate_hz}")
        self.rate_hz_nominal = float(rate_hz)
        self.policy = policy or SubscriptionPolicy()
        self._clock = clock
        self._lock = threading.Lock()
        rate = rate_hz if rate_hz > 0 else 1.0
        self._recv_times: collections.deque[float] = collections.deque(
            maxlen=max(8, int(rate * self.policy.rate_window_s * 2) + 8))
        self.recv_time_s: float | None = None
        self.first_recv_time_s: float | None = None
        self._sender_valid = False
        self._seq_ok = True
        self._counts: collections.Counter[str] = collections.Counter()

    def now(self) -> float:
        return self._clock()

    def record(self, now: float | None = None, *, sender_valid: bool = True, seq_ok: bool = True) -> None:
        """One good message received at ``now`` (monotonic s)."""
        now = self._clock() if now is None else now
        with self._lock:
            self.recv_time_s = now
            if self.first_recv_time_s is None:
                self.first_recv_time_s = now
            self._recv_times.append(now)
            self._sender_valid = bool(sender_valid)
            self._seq_ok = bool(seq_ok)
            self._counts["received"] += 1

    def count(self, what: str, n: int = 1) -> None:
        """Add ``n`` to counter ``what`` (clamped to int64)."""
        with self._lock:
            self._counts[what] = min(MAX_COUNTER, self._counts[what] + max(0, int(n)))

    def counters(self) -> dict[str, int]:
        with self._lock:
            return dict(self._counts)

    def age_s(self, now: float | None = None) -> float:
        with self._lock:
            t = self.recv_time_s
        if t is None:
            return float("inf")
        return (self._clock() if now is None else now) - t

    def rate_hz(self, now: float | None = None) -> float:
        """Average receive rate (Hz) over the last ``rate_window_s`` (or since the first message)."""
        now = self._clock() if now is None else now
        with self._lock:
            if self.first_recv_time_s is None:
                return 0.0
            span = min(self.policy.rate_window_s, now - self.first_recv_time_s)
            if span <= 0.0:
                return 0.0
            lo = now - span
            n = sum(1 for t in self._recv_times if lo < t <= now)
        return n / span

    def health(self, now: float | None = None) -> InputHealth:
        now = self._clock() if now is None else now
        age = self.age_s(now)
        rate = self.rate_hz(now)
        p, nominal = self.policy, self.rate_hz_nominal
        with self._lock:
            warm = self.first_recv_time_s is not None and now - self.first_recv_time_s >= p.rate_window_s
            sender_valid = self._sender_valid and self.recv_time_s is not None
            seq_ok = self._seq_ok
        if nominal > 0:
            alive = age < p.alive_periods / nominal
            at_rate = warm and abs(rate - nominal) <= p.rate_tolerance * nominal
        else:
            alive = age < p.irregular_alive_s
            at_rate = alive
        return InputHealth(alive, at_rate, sender_valid, seq_ok, age, rate, warm)
