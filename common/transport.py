"""Transport: publishers, subscriptions and liveliness over Zenoh, or in memory for unit tests.

Nodes receive a ``Transport`` (openpilot habit: devices and transport are passed in), so the same
agent code runs on a robot, in the simulator and in unit tests.

- ``Publisher.put(msg)`` stamps ``msg.seq`` (rising by one from 0) and ``msg.sent_s``
  (wall clock, s), encodes and sends with the topic's QoS (``common.topics``).
- ``Subscription`` (openpilot ``SubMaster`` for one topic) decodes each payload, counts and logs
  the ones that fail (never raises into the transport), keeps the latest message, optionally a
  bounded queue (``drain``), and knows its health: alive (age of the last message below
  ``alive_periods`` periods), at rate (average rate over ``rate_window_s`` within
  ``rate_tolerance`` of the topic's rate), the sender's ``valid`` flag, and rising sequence
  numbers. Ages are measured on the receiver's monotonic clock (robust to clock offsets).
- ``declare_liveliness(role, robot)`` declares the agent's liveliness token;
  ``watch_liveliness`` tracks which tokens are alive.

``ZenohTransport`` speaks eclipse-zenoh 1.x: peer mode with explicit listen/connect endpoints, or
client mode to a zenohd router; always TLS with mutual authentication and the fleet's access
control (``TransportConfig.security``, ``common.security``), multicast scouting off, listeners only
on the addresses named; the effective configuration is checked before the session opens (a bad
one is a ``ConfigError`` naming the field; a session Zenoh cannot open is a
``common.node.TransportError``). Always ``close()`` it (or use it as a context manager): a
process with an open Zenoh session may not exit.

Every payload is decoded with the receiver's stamp window (``SubscriptionPolicy``:
``max_stamp_future_s``, ``max_stamp_age_s``, against ``wall_clock``); rejected payloads are
counted (``decode_errors``, ``stamp_errors``) and never replace the latest message.
"""

from __future__ import annotations

import argparse
import collections
import json
import logging
import threading
import time
from abc import ABC, abstractmethod
from typing import Callable, Generic, Literal, TypeVar

from pydantic import Field, model_validator

from common.config import REPO_ROOT, ConfigError, StrictModel, resolve_config_path, with_overrides
from common.health import MAX_COUNTER, InputHealth, StreamMonitor, SubscriptionPolicy
from common.messages import (  # noqa: F401 - re-exported for nodes
    DecodeError,
    Message,
    StampError,
    StampWindow,
    bulk_data,
    decode_bulk,
    encode_bulk,
)
from common.node import TransportError, one_line
from common.security import (
    SecurityConfig,
    check_acl_fleet,
    check_effective,
    is_loopback_host,
    is_wildcard_host,
    parse_endpoint,
    security_files,
    tls_section,
)
from common.topics import QoS, Topic, check_id, liveliness_key

log = logging.getLogger(__name__)

M = TypeVar("M", bound=Message)
Clock = Callable[[], float]


# --------------------------------------------------------------------------------------------
# Configuration
# --------------------------------------------------------------------------------------------


class ConnectRetry(StrictModel):
    """How often a peer retries an unreachable connect endpoint (ms)."""

    period_init_ms: int = Field(100, gt=0, le=600_000)
    period_max_ms: int = Field(1000, gt=0, le=600_000)
    period_increase_factor: float = Field(2.0, ge=1.0, le=100.0)


class TransportConfig(StrictModel):
    """Zenoh session of an agent (or a simulator node).

    mode 'peer': listen on ``listen`` endpoints and connect to ``connect`` endpoints
    (``tls/<host>:<port>``); 'client': connect to the zenohd router(s) in ``connect``.
    ``zenoh_config_file``: a Zenoh json5 file (``deploy/zenoh/``) loaded first; the fields here
    override it. Relative paths are taken from the working directory, then the repo root.
    ``security``: TLS with mutual authentication and access control (``common.security``), on by
    default; off only when every endpoint is on loopback. Listeners bind the addresses named
    (loopback by default); a wildcard address (0.0.0.0, [::]) needs ``listen_all_interfaces``.
    Multicast scouting is always off: nothing is discovered that is not listed. The effective
    configuration (file + fields) is checked when the session opens (``zenoh_config``).
    """

    fleet: str = Field("default", description="namespace: copa/<fleet>/...")
    mode: Literal["peer", "client"] = "peer"
    listen: list[str] = Field(default_factory=list, max_length=64)
    connect: list[str] = Field(default_factory=list, max_length=64)
    listen_all_interfaces: bool = False
    multicast_scouting: bool = False
    gossip_scouting: bool = True
    zenoh_config_file: str | None = None
    connect_retry: ConnectRetry = ConnectRetry()
    subscription: SubscriptionPolicy = SubscriptionPolicy()
    security: SecurityConfig = SecurityConfig()

    @model_validator(mode="after")
    def _check(self) -> "TransportConfig":
        check_id(self.fleet, "fleet")
        if self.mode == "client" and not self.connect and self.zenoh_config_file is None:
            raise ValueError("client mode needs the router endpoint(s) in 'connect'")
        if self.multicast_scouting:
            raise ValueError("multicast_scouting: must be false (explicit endpoints only; nothing is discovered)")
        for what, eps in (("listen", self.listen), ("connect", self.connect)):
            for ep in eps:
                proto, host, _ = parse_endpoint(ep)  # ValueError names the endpoint
                if self.security.enabled and proto != "tls":
                    raise ValueError(f"{what} endpoint {ep!r}: with security on, endpoints are tls/<host>:<port>")
                if what == "listen" and is_wildcard_host(host) and not self.listen_all_interfaces:
                    raise ValueError(f"listen endpoint {ep!r} binds every interface: name an address "
                                     "or set listen_all_interfaces: true")
                if not self.security.enabled and not is_loopback_host(host):
                    raise ValueError(f"{what} endpoint {ep!r}: security.enabled false is allowed only on loopback")
        return self


# --------------------------------------------------------------------------------------------
# Subscription: latest sample + health (transport independent)
# --------------------------------------------------------------------------------------------


SubscriptionHealth = InputHealth
"""A subscription's health snapshot (``common.health.InputHealth``)."""


class Subscription(Generic[M]):
    """Receives one topic of one key expression. Thread-safe: payloads arrive on transport
    threads, the node reads from its own.

    Each payload is decoded with the receiver's stamp window (``wall_clock`` now, the policy's
    ``max_stamp_future_s`` / ``max_stamp_age_s``; ``wall_clock=None``: no stamp check, for
    unit tests replaying simulated time). Rejections are counted (``decode_errors``,
    ``stamp_errors``) and logged at most once per ``log_interval_s``; a rejected message never
    replaces ``latest``. queue_size > 0 keeps the last ``queue_size`` messages for ``drain()``
    (for consumers that need every sample, e.g. encoder ticks); ``on_message(msg)`` is called on
    the transport thread for each good message (keep it short; exceptions in it are logged).
    """

    def __init__(
        self,
        topic: Topic,
        key: str,
        policy: SubscriptionPolicy | None = None,
        *,
        queue_size: int = 0,
        on_message: Callable[[M], None] | None = None,
        clock: Clock = time.monotonic,
        wall_clock: Clock | None = time.time,
    ):
        self.topic = topic
        self.key = key
        self.policy = policy or SubscriptionPolicy()
        self._clock = clock
        self._wall = wall_clock
        self._lock = threading.Lock()
        self._on_message = on_message
        self._queue: collections.deque[M] | None = collections.deque(maxlen=queue_size) if queue_size > 0 else None
        self.monitor = StreamMonitor(topic.rate_hz, self.policy, clock)
        self.latest: M | None = None
        self.recv_time_s: float | None = None  # monotonic receive time of ``latest``
        self.count = 0  # good messages
        self.decode_errors = 0  # payloads that are not a valid message
        self.stamp_errors = 0  # valid messages stamped outside the receiver's window
        self.seq_errors = 0  # sequence numbers that did not rise (or jumped beyond max_seq_jump)
        self.seq_gaps = 0  # messages missing between rising sequence numbers
        self.last_error: str | None = None
        self._last_log_s = -float("inf")
        self._errors_since_log = 0
        self._closed = False
        self._undeclare: Callable[[], None] | None = None

    # ---------------------------------------------------------------- receiving

    def _window(self) -> StampWindow | None:
        if self._wall is None:
            return None
        p = self.policy
        return StampWindow(self._wall(), p.max_stamp_future_s, p.max_stamp_age_s)

    def _decode(self, payload: bytes) -> M:
        if self.topic.bulk:
            return decode_bulk(self.topic.msg_type, payload, self._window())[0]  # type: ignore[return-value]
        return self.topic.msg_type.decode(payload, self._window())  # type: ignore[return-value]

    def deliver(self, payload: bytes, recv_time_s: float | None = None) -> bool:
        """Handle one payload (called by the transport). Returns False if it was rejected."""
        now = self._clock() if recv_time_s is None else recv_time_s
        try:
            msg = self._decode(payload)
        except StampError as err:
            self._count_error(str(err), now, stamp=True)
            return False
        except DecodeError as err:
            self._count_error(str(err), now)
            return False
        with self._lock:
            if self._closed:
                return False
            prev = self.latest
            seq_ok = True
            if prev is not None:
                jump = msg.seq - prev.seq
                if jump <= 0 or jump > self.policy.max_seq_jump:
                    self.seq_errors += 1  # a restarted sender, a duplicate or a forged number
                    seq_ok = False
                else:
                    self.seq_gaps += jump - 1
            self.latest = msg
            self.recv_time_s = now
            self.count += 1
            if self._queue is not None:
                self._queue.append(msg)
        self.monitor.record(now, sender_valid=bool(msg.valid), seq_ok=seq_ok)
        if self._on_message is not None:
            try:
                self._on_message(msg)
            except Exception:  # noqa: BLE001 - a consumer's bug must not kill the transport thread
                log.exception("on_message callback of %s failed", self.key)
        return True

    def _count_error(self, text: str, now: float, stamp: bool = False) -> None:
        with self._lock:
            if stamp:
                self.stamp_errors += 1
            else:
                self.decode_errors += 1
            self.last_error = text
            self._errors_since_log += 1
            due = now - self._last_log_s >= self.policy.log_interval_s
            if due:
                n, self._errors_since_log, self._last_log_s = self._errors_since_log, 0, now
            total = self.decode_errors + self.stamp_errors
        if due:
            log.warning("%s: rejected %d payload(s), %d in total; last: %s", self.key, n, total, text)

    # ---------------------------------------------------------------- reading

    def drain(self) -> list[M]:
        """Messages received since the last drain, oldest first (needs queue_size > 0)."""
        if self._queue is None:
            raise RuntimeError(f"subscription {self.key} has no queue (queue_size=0)")
        with self._lock:
            out = list(self._queue)
            self._queue.clear()
        return out

    @property
    def first_recv_time_s(self) -> float | None:
        return self.monitor.first_recv_time_s

    def age_s(self, now: float | None = None) -> float:
        """Seconds since the latest good message (monotonic clock); inf if none yet."""
        return self.monitor.age_s(now)

    def rate_hz(self, now: float | None = None) -> float:
        """Average receive rate (Hz) over the last ``rate_window_s`` (or since the first message)."""
        return self.monitor.rate_hz(now)

    def health(self, now: float | None = None) -> InputHealth:
        return self.monitor.health(now)

    def alive(self, now: float | None = None) -> bool:
        return self.health(now).alive

    def at_rate(self, now: float | None = None) -> bool:
        return self.health(now).at_rate

    def valid(self, now: float | None = None) -> bool:
        """Alive, at rate, the sender says valid, and the sequence numbers rose."""
        return self.health(now).valid

    def counters(self) -> dict[str, int]:
        with self._lock:
            return {
                "received": self.count,
                "decode_errors": self.decode_errors,
                "stamp_errors": self.stamp_errors,
                "seq_errors": self.seq_errors,
                "seq_gaps": min(self.seq_gaps, MAX_COUNTER),
            }

    def close(self) -> None:
        with self._lock:
            self._closed = True
            undeclare, self._undeclare = self._undeclare, None
        if undeclare is not None:
            undeclare()


# --------------------------------------------------------------------------------------------
# Interfaces
# --------------------------------------------------------------------------------------------


class Publisher(ABC):
    """Publishes one topic on one key; owns the topic's sequence numbers."""

    def __init__(self, topic: Topic, key: str):
        self.topic = topic
        self.key = key
        self.seq = 0  # next sequence number
        self.published = 0
        self.wall_clock: Clock = time.time  # stamps sent_s; the transport sets its own

    def _stamp(self, msg: Message) -> None:
        if not isinstance(msg, self.topic.msg_type):
            raise TypeError(f"{self.key} carries {self.topic.msg_type.__name__}, got {type(msg).__name__}")
        msg.seq = self.seq
        msg.sent_s = self.wall_clock()
        self.seq += 1

    def put(self, msg: Message) -> None:
        """Stamp seq and sent_s, encode and send (small messages)."""
        if self.topic.bulk:
            raise TypeError(f"{self.key} is a bulk topic: use put_bulk(header, data)")
        self._stamp(msg)
        self._send(msg.encode())
        self.published += 1

    def put_bulk(self, header: Message, data: bytes | bytearray | memoryview) -> None:
        """Stamp the header, then send header JSON + raw bytes."""
        self._stamp(header)
        self._send(encode_bulk(header, data))
        self.published += 1

    @abstractmethod
    def _send(self, payload: bytes) -> None: ...

    @abstractmethod
    def has_subscribers(self) -> bool:
        """Whether a subscriber (in any connected process) currently matches this key."""

    def wait_for_subscribers(self, timeout_s: float, poll_s: float = 0.01,
                             stop: threading.Event | None = None) -> bool:
        """Block until ``has_subscribers()``, ``timeout_s`` (s) passes or ``stop`` is set (checked
        every ``poll_s``, so a signal ends the wait at once); returns ``has_subscribers()``."""
        stop = stop if stop is not None else threading.Event()
        deadline = time.monotonic() + timeout_s
        while not self.has_subscribers():
            left = deadline - time.monotonic()
            if left <= 0 or stop.is_set():
                return False
            stop.wait(min(poll_s, left))
        return True

    def close(self) -> None:  # noqa: B027 - optional
        pass


class LivelinessWatch:
    """The set of alive liveliness keys under a key expression, kept up to date by the transport."""

    def __init__(self, key_expr: str):
        self.key_expr = key_expr
        self._alive: set[str] = set()
        self._lock = threading.Lock()
        self._changed = threading.Condition(self._lock)
        self._undeclare: Callable[[], None] | None = None

    def _update(self, key: str, alive: bool) -> None:
        with self._changed:
            (self._alive.add if alive else self._alive.discard)(key)
            self._changed.notify_all()

    @property
    def alive(self) -> set[str]:
        with self._lock:
            return set(self._alive)

    def wait_for(self, key: str, alive: bool, timeout_s: float) -> bool:
        """Block until ``key`` is (alive=True) or is not (alive=False) alive; False on timeout."""
        deadline = time.monotonic() + timeout_s
        with self._changed:
            while (key in self._alive) != alive:
                left = deadline - time.monotonic()
                if left <= 0:
                    return False
                self._changed.wait(left)
            return True

    def close(self) -> None:
        undeclare, self._undeclare = self._undeclare, None
        if undeclare is not None:
            undeclare()


class LivelinessToken:
    def __init__(self, key: str, undeclare: Callable[[], None]):
        self.key = key
        self._undeclare: Callable[[], None] | None = undeclare

    def undeclare(self) -> None:
        u, self._undeclare = self._undeclare, None
        if u is not None:
            u()


class Transport(ABC):
    """Publish/subscribe for one fleet. Keys come from ``common.topics``."""

    def __init__(self, fleet: str, policy: SubscriptionPolicy | None = None, clock: Clock = time.monotonic,
                 wall_clock: Clock | None = time.time):
        self.fleet = check_id(fleet, "fleet")
        self.policy = policy or SubscriptionPolicy()
        self.clock = clock
        self.wall_clock = wall_clock
        self._closables: list = []

    def publisher(self, topic: Topic, robot: str) -> Publisher:
        pub = self._publisher(topic, topic.key(self.fleet, robot), topic.qos)
        if self.wall_clock is not None:
            pub.wall_clock = self.wall_clock
        self._closables.append(pub)
        return pub

    def subscribe(
        self,
        topic: Topic,
        robot: str,
        *,
        queue_size: int = 0,
        on_message: Callable[[Message], None] | None = None,
        policy: SubscriptionPolicy | None = None,
    ) -> Subscription:
        """Subscribe to ``topic`` of robot ``robot`` ('*' for every robot of the fleet)."""
        key = topic.key_any_robot(self.fleet) if robot == "*" else topic.key(self.fleet, robot)
        sub: Subscription = Subscription(
            topic, key, policy or self.policy, queue_size=queue_size, on_message=on_message, clock=self.clock,
            wall_clock=self.wall_clock,
        )
        sub._undeclare = self._subscribe_raw(key, sub.deliver)
        self._closables.append(sub)
        return sub

    def declare_liveliness(self, role: str, robot: str) -> LivelinessToken:
        """Declare this agent's token ``copa/<fleet>/alive/<role>/<robot>``."""
        key = liveliness_key(self.fleet, role, robot)
        token = LivelinessToken(key, self._declare_token(key))
        self._closables.append(token)
        return token

    def watch_liveliness(self, role: str = "*", robot: str = "*") -> LivelinessWatch:
        watch = LivelinessWatch(liveliness_key(self.fleet, role, robot))
        watch._undeclare = self._watch_tokens(watch.key_expr, watch._update)
        self._closables.append(watch)
        return watch

    def put_raw(self, key: str, payload: bytes, qos: QoS | None = None) -> None:
        """Send raw bytes on a key (tools and tests, e.g. to inject a malformed payload)."""
        self._publisher(None, key, qos or QoS())._send(payload)

    def close(self) -> None:
        for c in reversed(self._closables):
            try:
                c.undeclare() if isinstance(c, LivelinessToken) else c.close()
            except Exception:  # noqa: BLE001 - best effort at shutdown
                log.debug("closing %r failed", c, exc_info=True)
        self._closables.clear()
        self._close()

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # ---- implementation hooks
    @abstractmethod
    def _publisher(self, topic: Topic | None, key: str, qos: QoS) -> Publisher: ...

    @abstractmethod
    def _subscribe_raw(self, key_expr: str, deliver: Callable[[bytes], bool]) -> Callable[[], None]: ...

    @abstractmethod
    def _declare_token(self, key: str) -> Callable[[], None]: ...

    @abstractmethod
    def _watch_tokens(self, key_expr: str, update: Callable[[str, bool], None]) -> Callable[[], None]: ...

    def _close(self) -> None:  # noqa: B027 - optional
        pass


# --------------------------------------------------------------------------------------------
# In memory
# --------------------------------------------------------------------------------------------


def key_matches(key_expr: str, key: str) -> bool:
    """Zenoh-style matching of a concrete key against an expression with '*' (one chunk) and
    '**' (any number of chunks)."""

    def match(e: list[str], k: list[str]) -> bool:
        if not e:
            return not k
        if e[0] == "**":
            return any(match(e[1:], k[i:]) for i in range(len(k) + 1))
        return bool(k) and (e[0] == "*" or e[0] == k[0]) and match(e[1:], k[1:])

    return match(key_expr.split("/"), key.split("/"))


class InMemoryBus:
    """What several ``InMemoryTransport``s share: delivery is synchronous, in the caller's thread."""

    def __init__(self):
        self._lock = threading.Lock()
        self._subs: dict[int, tuple[str, Callable[[bytes], bool]]] = {}
        self._tokens: dict[int, str] = {}
        self._watchers: dict[int, tuple[str, Callable[[str, bool], None]]] = {}
        self._next = 0
        self.sent: collections.Counter[str] = collections.Counter()

    def _id(self) -> int:
        self._next += 1
        return self._next

    def put(self, key: str, payload: bytes) -> None:
        with self._lock:
            targets = [d for e, d in self._subs.values() if key_matches(e, key)]
            self.sent[key] += 1
        for deliver in targets:
            deliver(bytes(payload))

    def has_subscribers(self, key: str) -> bool:
        with self._lock:
            return any(key_matches(e, key) for e, _ in self._subs.values())

    def subscribe(self, key_expr: str, deliver: Callable[[bytes], bool]) -> Callable[[], None]:
        with self._lock:
            i = self._id()
            self._subs[i] = (key_expr, deliver)
        return lambda: self._subs.pop(i, None)

    def declare_token(self, key: str) -> Callable[[], None]:
        with self._lock:
            i = self._id()
            self._tokens[i] = key
            watchers = [u for e, u in self._watchers.values() if key_matches(e, key)]
        for u in watchers:
            u(key, True)

        def undeclare() -> None:
            with self._lock:
                k = self._tokens.pop(i, None)
                still = k is not None and k in self._tokens.values()
                ws = [u for e, u in self._watchers.values() if k is not None and key_matches(e, k)]
            if k is not None and not still:
                for u in ws:
                    u(k, False)

        return undeclare

    def watch(self, key_expr: str, update: Callable[[str, bool], None]) -> Callable[[], None]:
        with self._lock:
            i = self._id()
            self._watchers[i] = (key_expr, update)
            present = {k for k in self._tokens.values() if key_matches(key_expr, k)}
        for k in present:
            update(k, True)
        return lambda: self._watchers.pop(i, None)


class _InMemoryPublisher(Publisher):
    def __init__(self, bus: InMemoryBus, topic: Topic | None, key: str):
        super().__init__(topic, key)  # type: ignore[arg-type]
        self._bus = bus

    def _send(self, payload: bytes) -> None:
        self._bus.put(self.key, payload)

    def has_subscribers(self) -> bool:
        return self._bus.has_subscribers(self.key)


class InMemoryTransport(Transport):
    """For unit tests: transports built on one ``InMemoryBus`` see each other; ``clock`` (monotonic
    seconds) is injectable so health can be tested without sleeping, and so is ``wall_clock``
    (s, the receiver's clock for the stamp window; None: stamps unchecked, for tests that
    publish simulated time)."""

    def __init__(self, bus: InMemoryBus | None = None, fleet: str = "test", policy: SubscriptionPolicy | None = None,
                 clock: Clock = time.monotonic, wall_clock: Clock | None = time.time):
        super().__init__(fleet, policy, clock, wall_clock)
        self.bus = bus or InMemoryBus()

    def _publisher(self, topic, key, qos):
        return _InMemoryPublisher(self.bus, topic, key)

    def _subscribe_raw(self, key_expr, deliver):
        return self.bus.subscribe(key_expr, deliver)

    def _declare_token(self, key):
        return self.bus.declare_token(key)

    def _watch_tokens(self, key_expr, update):
        return self.bus.watch(key_expr, update)


# --------------------------------------------------------------------------------------------
# Zenoh
# --------------------------------------------------------------------------------------------


_EFFECTIVE_KEYS = ("mode", "listen", "connect", "scouting", "transport", "access_control")


def zenoh_config(cfg: TransportConfig, identity: tuple[str, str] | None = None):
    """Build a ``zenoh.Config`` from a ``TransportConfig``: the json5 file first, the fields on
    top, then the security section (TLS files of ``identity`` = (role, id), unless
    ``cfg.security.identity`` names one; only tls links; the fleet's access control). The
    effective result is checked (``common.security.check_effective``); every problem is a
    ``ConfigError`` naming it."""
    import zenoh

    if cfg.zenoh_config_file:
        path = resolve_config_path(cfg.zenoh_config_file, base=REPO_ROOT, what="zenoh config file")
        try:
            zc = zenoh.Config.from_file(str(path))
        except Exception as err:  # noqa: BLE001 - zenoh raises ZError
            raise ConfigError(f"zenoh config file {path}: {one_line(err)}") from None
    else:
        zc = zenoh.Config()
    zc.insert_json5("mode", json.dumps(cfg.mode))
    if cfg.listen or not cfg.zenoh_config_file:
        zc.insert_json5("listen/endpoints", json.dumps(cfg.listen))
    if cfg.connect or not cfg.zenoh_config_file:
        zc.insert_json5("connect/endpoints", json.dumps(cfg.connect))
    zc.insert_json5("connect/retry", cfg.connect_retry.model_dump_json())
    zc.insert_json5("scouting/multicast/enabled", "false")
    zc.insert_json5("scouting/gossip/enabled", json.dumps(cfg.gossip_scouting))
    sec = cfg.security
    if sec.enabled:
        files = security_files(sec, identity)
        check_acl_fleet(files.acl, cfg.fleet, f"transport.security.access_control ({sec.access_control})")
        zc.insert_json5("transport/link/protocols", json.dumps(["tls"]))
        zc.insert_json5("transport/link/tls", json.dumps(tls_section(sec, files)))
        zc.insert_json5("access_control", json.dumps(files.acl))
    effective = {k: json.loads(zc.get_json(k)) for k in _EFFECTIVE_KEYS}
    check_effective(effective, secure=sec.enabled, listen_all_interfaces=cfg.listen_all_interfaces)
    return zc


class _ZenohPublisher(Publisher):
    def __init__(self, session, topic: Topic | None, key: str, qos: QoS):
        import zenoh

        super().__init__(topic, key)  # type: ignore[arg-type]
        self._pub = session.declare_publisher(
            key,
            priority=_ZENOH_PRIORITY[qos.priority](),
            congestion_control=zenoh.CongestionControl.DROP if qos.congestion == "drop" else zenoh.CongestionControl.BLOCK,
            express=qos.express,
        )

    def _send(self, payload: bytes) -> None:
        self._pub.put(payload)

    def has_subscribers(self) -> bool:
        return bool(self._pub.matching_status.matching)

    def close(self) -> None:
        pub, self._pub = self._pub, None
        if pub is not None:
            pub.undeclare()


def _prio(name: str):
    def get():
        import zenoh

        return getattr(zenoh.Priority, name)

    return get


_ZENOH_PRIORITY = {
    "real_time": _prio("REAL_TIME"),
    "interactive_high": _prio("INTERACTIVE_HIGH"),
    "interactive_low": _prio("INTERACTIVE_LOW"),
    "data_high": _prio("DATA_HIGH"),
    "data": _prio("DATA"),
    "data_low": _prio("DATA_LOW"),
    "background": _prio("BACKGROUND"),
}


class ZenohTransport(Transport):
    """A Zenoh session for one agent. Payload callbacks run on Zenoh's threads."""

    def __init__(self, cfg: TransportConfig, clock: Clock = time.monotonic, identity: tuple[str, str] | None = None):
        """Open the session (``zenoh_config(cfg, identity)``): ConfigError for a bad or unsafe
        configuration, ``common.node.TransportError`` when Zenoh cannot open it."""
        import zenoh

        super().__init__(cfg.fleet, cfg.subscription, clock)
        self.cfg = cfg
        zc = zenoh_config(cfg, identity)
        try:
            self.session = zenoh.open(zc)
        except Exception as err:  # noqa: BLE001 - zenoh raises ZError
            raise TransportError(f"cannot open the Zenoh session: {one_line(err)}") from None
        self._raw_pubs: dict[str, _ZenohPublisher] = {}
        who = f", identity {cfg.security.identity or '/'.join(identity or ('?', '?'))}" if cfg.security.enabled else ""
        log.info("zenoh %s session %s: listen %s, connect %s, %s%s", cfg.mode, self.session.zid(), cfg.listen,
                 cfg.connect, "TLS+mTLS+ACL" if cfg.security.enabled else "INSECURE (loopback only)", who)

    def _publisher(self, topic, key, qos):
        if topic is None:  # put_raw: reuse one publisher per key
            if key not in self._raw_pubs:
                self._raw_pubs[key] = _ZenohPublisher(self.session, None, key, qos)
            return self._raw_pubs[key]
        return _ZenohPublisher(self.session, topic, key, qos)

    def _subscribe_raw(self, key_expr, deliver):
        clock = self.clock

        def on_sample(sample) -> None:
            try:
                deliver(sample.payload.to_bytes(), clock())
            except Exception:  # noqa: BLE001 - never raise into zenoh
                log.exception("delivering a sample on %s failed", key_expr)

        sub = self.session.declare_subscriber(key_expr, on_sample)
        return sub.undeclare

    def _declare_token(self, key):
        return self.session.liveliness().declare_token(key).undeclare

    def _watch_tokens(self, key_expr, update):
        import zenoh

        def on_sample(sample) -> None:
            update(str(sample.key_expr), sample.kind == zenoh.SampleKind.PUT)

        sub = self.session.liveliness().declare_subscriber(key_expr, on_sample, history=True)
        return sub.undeclare

    def _close(self) -> None:
        for p in self._raw_pubs.values():
            p.close()
        self._raw_pubs.clear()
        if not self.session.is_closed():
            self.session.close()


def open_transport(cfg: TransportConfig, identity: tuple[str, str] | None = None) -> ZenohTransport:
    """A Zenoh session for a node whose identity is (role, id) (see ``ZenohTransport``)."""
    return ZenohTransport(cfg, identity=identity)


# --------------------------------------------------------------------------------------------
# Command-line edge
# --------------------------------------------------------------------------------------------


def add_cli_arguments(parser: argparse.ArgumentParser) -> None:
    """Transport overrides shared by the ``copa`` subcommands that open a session (each value is
    checked where it is parsed: a bad one ends in one line naming the option, exit code 2)."""
    from common import cliargs

    g = parser.add_argument_group("transport (overrides the config file)")
    g.add_argument("--fleet", type=cliargs.key_chunk, help="fleet namespace (copa/<fleet>/...; default: the config's)")
    g.add_argument("--mode", choices=("peer", "client"), help="Zenoh mode (default: the config's)")
    g.add_argument("--listen", action="append", type=cliargs.zenoh_endpoint, metavar="ENDPOINT",
                   help="listen endpoint, e.g. tls/127.0.0.1:7447 (repeatable; default: the config's)")
    g.add_argument("--connect", action="append", type=cliargs.zenoh_endpoint, metavar="ENDPOINT",
                   help="connect endpoint, e.g. tls/192.168.10.2:7447 (repeatable; default: the config's)")
    g.add_argument("--no-multicast", dest="multicast", action="store_false", default=None,
                   help="multicast scouting off (always: the default, kept for scripts)")
    g.add_argument("--zenoh-config", type=cliargs.existing_file, metavar="JSON5",
                   help="Zenoh json5 config file loaded first (deploy/zenoh/; default: the config's)")
    g.add_argument("--pki", type=cliargs.existing_dir, metavar="DIR",
                   help="PKI directory of `copa deploy certs` (transport.security.pki_dir; default: the config's)")
    g.add_argument("--identity", type=cliargs.identity, metavar="ROLE/ID",
                   help="this process's identity, its certificate <role>-<id>.pem (default: the node's own)")


def config_from_cli(args: argparse.Namespace, base: TransportConfig | None = None) -> TransportConfig:
    """``base`` with the CLI overrides of ``add_cli_arguments`` applied, validated like the file
    (``common.config.with_overrides``: ConfigError naming the field)."""
    base = base or TransportConfig()
    fields: dict = {}
    for name, field in (("fleet", "fleet"), ("mode", "mode"), ("listen", "listen"), ("connect", "connect"),
                        ("zenoh_config", "zenoh_config_file")):
        value = getattr(args, name, None)
        if value is not None:
            fields[field] = str(value) if name == "zenoh_config" else value
    sec = {}
    if getattr(args, "pki", None) is not None:
        sec["pki_dir"] = str(args.pki)
    if getattr(args, "identity", None) is not None:
        sec["identity"] = args.identity
    if sec:
        fields["security"] = {**base.security.model_dump(), **sec}
    return with_overrides(base, "command line", **fields) if fields else base
