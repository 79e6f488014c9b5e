"""Wheel-encoder drivers behind one interface.

``EncoderDriver.poll()`` returns the readings that arrived since the last call, oldest first, as
``ugv_agent.odometry.EncoderReading`` (stamp_s wall clock s, cumulative ticks); ``health(now)``
and ``counters()`` make a driver an input of ``common.node.InputSet``. Two drivers:

- ``SimEncoderDriver``: the simulator's ticks over the transport (``copa sim ugv`` publishes
  ``WheelEncoderTicks`` on ``copa/<fleet>/ugv/<id>/encoders``); stamps are the simulator's
  sampling times. Malformed payloads and stamps outside the window are counted by the
  subscription.
- ``SerialEncoderDriver``: a microcontroller on a serial line (pyserial; any pyserial URL:
  ``/dev/ttyACM0``, ``loop://``, ``socket://host:port``), stamped from the board's sequence
  number and period (``BoardClock``), not from arrival alone.

Serial line protocol (ASCII, one reading per line, NMEA-style)::

    $ENC,<seq>,<left_ticks>,<right_ticks>*<CS>\\r\\n

- the board samples both counters and sends one line every ``1 / board_rate_hz`` seconds of its
  own clock (e.g. 50 Hz, the odometry's ``sample_rate_hz``), within ``drift_ppm`` of nominal;
- ``seq``: the board's line counter, decimal, +1 per line, modulo 65536; lost lines show as a
  jump (counted in ``seq_gaps``); a repeated number is dropped (``seq_repeats``);
- ``left_ticks`` / ``right_ticks``: cumulative quadrature counts, signed decimal within
  ``counter_bits`` (two's complement), positive = forward wheel rotation; the driver unwraps the
  board's wrap-around into unbounded counts; a value outside the width is malformed;
- ``CS``: two hex digits, XOR of every byte between ``$`` and ``*`` (exclusive);
- ``\\r`` is optional; lines longer than ``max_line_bytes`` or failing any check are dropped and
  counted in ``malformed`` (never raised).

Stamping (``BoardClock``): line n (the unwrapped seq) was sampled at ``o + n T`` (T = 1 /
board_rate_hz), where the offset o tracks the smallest ``arrival - line transmission time - n T``
seen (the line that waited least in buffers shows the phase), rising at most ``drift_ppm``. Lines
that arrive together after a read stall therefore keep their true spacing T; a seq jump is a gap
of that many periods. A stamp that would lie after its arrival (the seq jumped ahead: the board
restarted) or a line later than ``max_latency_s`` (a silence longer than the seq can count, a
board clock far off nominal) re-anchors the clock on that line (``board_restarts`` /
``stamp_reanchors``).

Example: ``$ENC,17,20480,-1024*2B`` (checksum from ``nmea_checksum``).
"""

from __future__ import annotations

import collections
import logging
import threading
import time
from abc import ABC, abstractmethod
from typing import Literal

from pydantic import Field

from common.config import StrictModel
from common.health import InputHealth, StreamMonitor
from common.messages import WheelEncoderTicks
from common.topics import topic
from common.transport import Subscription, Transport
from ugv_agent.odometry import EncoderReading

log = logging.getLogger(__name__)

SEQ_MODULUS = 65536
LOG_INTERVAL_S = 5.0  # at most one warning line per interval
SENTENCE = "ENC"


class EncoderDriver(ABC):
    """A source of wheel-encoder readings."""

    name: str = "encoders"

    @abstractmethod
    def poll(self) -> list[EncoderReading]:
        """Readings received since the last call, oldest first (never blocks)."""

    @abstractmethod
    def counters(self) -> dict[str, int]:
        """Cumulative counts: at least 'readings' and 'malformed'."""

    @abstractmethod
    def health(self, now: float | None = None) -> InputHealth:
        """Alive / at rate / valid of the readings (monotonic clock, ``common.health``)."""

    def close(self) -> None:  # noqa: B027 - optional
        pass


# --------------------------------------------------------------------------------------------
# Simulator (over the transport)
# --------------------------------------------------------------------------------------------


class SimEncoderConfig(StrictModel):
    """Ticks from ``copa sim ugv`` over the transport; ``queue_size``: readings kept between polls."""

    kind: Literal["sim"] = "sim"
    queue_size: int = Field(64, gt=0, le=1_000_000)


class SimEncoderDriver(EncoderDriver):
    name = "sim"

    def __init__(self, transport: Transport, robot_id: str, cfg: SimEncoderConfig | None = None):
        cfg = cfg or SimEncoderConfig()
        self.sub: Subscription[WheelEncoderTicks] = transport.subscribe(
            topic("ugv_encoders"), robot_id, queue_size=cfg.queue_size
        )
        self._readings = 0

    def poll(self) -> list[EncoderReading]:
        out = [EncoderReading(m.stamp_s, m.left_ticks, m.right_ticks) for m in self.sub.drain()]
        self._readings += len(out)
        return out

    def counters(self) -> dict[str, int]:
        c = self.sub.counters()
        return {"readings": self._readings, "malformed": c["decode_errors"], "stamp_rejected": c["stamp_errors"],
                "seq_errors": c["seq_errors"], "seq_gaps": c["seq_gaps"]}

    def health(self, now: float | None = None) -> InputHealth:
        return self.sub.health(now)

    def close(self) -> None:
        self.sub.close()


# --------------------------------------------------------------------------------------------
# Serial line
# --------------------------------------------------------------------------------------------


class SerialEncoderConfig(StrictModel):
    """A board speaking the line protocol of this module's docstring."""

    kind: Literal["serial"] = "serial"
    port: str = Field("/dev/ttyACM0", description="device path or pyserial URL")
    baudrate: int = Field(115200, gt=0, le=100_000_000)
    read_timeout_s: float = Field(0.1, gt=0.0, le=10.0, description="readline timeout (bounds shutdown time)")
    reopen_interval_s: float = Field(1.0, gt=0.0, le=600.0, description="retry period after the port fails")
    counter_bits: int = Field(32, ge=8, le=64, description="width of the board's tick counters")
    board_rate_hz: float = Field(50.0, gt=0.0, le=10_000.0, description="lines per second of the board's clock")
    drift_ppm: float = Field(1000.0, ge=0.0, le=50_000.0,
                             description="how far the board's clock may run slow of nominal (ppm)")
    max_latency_s: float = Field(2.0, gt=0.0, le=600.0,
                                 description="a line later than this re-anchors the stamps (s)")
    max_line_bytes: int = Field(128, gt=8, le=4096)
    queue_size: int = Field(256, gt=0, le=1_000_000)


def nmea_checksum(body: str) -> str:
    """Two hex digits: XOR of the bytes of ``body`` (the text between '$' and '*')."""
    cs = 0
    for b in body.encode("ascii"):
        cs ^= b
    return f"{cs:02X}"


def format_line(seq: int, left_ticks: int, right_ticks: int) -> bytes:
    """One protocol line (what the board sends), for tests and board firmware authors."""
    body = f"{SENTENCE},{seq % SEQ_MODULUS},{left_ticks},{right_ticks}"
    return f"${body}*{nmea_checksum(body)}\r\n".encode("ascii")


class LineError(ValueError):
    """A serial line that does not follow the protocol."""


def parse_line(line: bytes, counter_bits: int = 64) -> tuple[int, int, int]:
    """(seq, left_ticks, right_ticks) of one line (with or without its terminator); LineError else
    (also for counts outside ``counter_bits``, two's complement or unsigned)."""
    try:
        text = line.decode("ascii").strip()
    except UnicodeDecodeError:
        raise LineError("not ASCII") from None
    if not text.startswith("$") or "*" not in text:
        raise LineError(f"no $...*CS frame: {text[:40]!r}")
    body, _, cs = text[1:].rpartition("*")
    if len(cs) != 2 or cs.upper() != nmea_checksum(body):
        raise LineError(f"bad checksum {cs!r} (expected {nmea_checksum(body)}): {text[:40]!r}")
    fields = body.split(",")
    if len(fields) != 4 or fields[0] != SENTENCE:
        raise LineError(f"expected {SENTENCE},seq,left,right: {text[:40]!r}")
    try:
        seq, left, right = (int(f) for f in fields[1:])
    except ValueError:
        raise LineError(f"non-integer field: {text[:40]!r}") from None
    if not 0 <= seq < SEQ_MODULUS:
        raise LineError(f"seq {seq} out of range")
    lo, hi = -(1 << (counter_bits - 1)), (1 << counter_bits) - 1
    for v in (left, right):
        if not lo <= v <= hi:
            raise LineError(f"count {v} outside {counter_bits} bits")
    return seq, left, right


class BoardClock:
    """Stamps of the lines of a board that sends line n at o + n T of its own clock (module
    docstring). ``stamp(seq, arrival_s, tx_s)`` -> (stamp_s, lines lost before this one), or None
    for a repeated seq. arrival_s: host wall clock (s) at the line's end; tx_s: the line's
    transmission time (s). ``counts``: seq_gaps, seq_repeats, board_restarts, stamp_reanchors.

    Besides the two re-anchors of the module docstring, when every line of the last
    ``window_s`` came later than o by more than ``max(2 T, 10 ms)`` the host clock stepped (or the
    board runs slower than ``drift_ppm``): o moves up to the window's smallest phase at once. A
    read stall cannot do that: the lines after it arrive on time again.
    """

    def __init__(self, rate_hz: float, drift_ppm: float = 1000.0, max_latency_s: float = 2.0,
                 modulus: int = SEQ_MODULUS, window_s: float = 1.0):
        self.period_s = 1.0 / rate_hz
        self.drift = drift_ppm * 1e-6
        self.max_latency_s = max_latency_s
        self.modulus = modulus
        self.counts: collections.Counter[str] = collections.Counter(
            {"seq_gaps": 0, "seq_repeats": 0, "board_restarts": 0, "stamp_reanchors": 0})
        self._phases: collections.deque[float] = collections.deque(maxlen=max(8, int(round(window_s * rate_hz))))
        self._late_s = max(2.0 * self.period_s, 0.01)
        self._last_seq: int | None = None
        self._last_arrival = 0.0
        self._n = 0  # unwrapped line index
        self._offset = 0.0  # o (s)

    def _anchor(self, seq: int, arrival_s: float, n: int, o: float) -> None:
        self._last_seq, self._last_arrival, self._n, self._offset = seq, arrival_s, n, o

    def stamp(self, seq: int, arrival_s: float, tx_s: float = 0.0) -> tuple[float, int] | None:
        T = self.period_s
        t = arrival_s - tx_s
        if self._last_seq is None:
            self._anchor(seq, arrival_s, 0, t)
            self._phases.append(t)
            return t, 0
        d = (seq - self._last_seq) % self.modulus
        if d == 0:
            self.counts["seq_repeats"] += 1
            return None
        n = self._n + d
        lost = d - 1
        o = self._offset + self.drift * max(0.0, arrival_s - self._last_arrival)  # a slow board: rise
        phase = t - n * T
        ahead = phase < o - 0.5 * T  # stamped after its arrival: the seq jumped ahead of time
        if ahead or phase - o > self.max_latency_s:
            self.counts["board_restarts" if ahead else "stamp_reanchors"] += 1
            lost = 0
            n = self._n + max(1, round((t - (self._offset + self._n * T)) / T))
            o = phase = t - n * T
            self._phases.clear()
        o = min(o, phase)
        self._phases.append(phase)
        if len(self._phases) == self._phases.maxlen and min(self._phases) - o > self._late_s:
            self.counts["stamp_reanchors"] += 1
            o = min(self._phases)
        self.counts["seq_gaps"] += lost
        self._anchor(seq, arrival_s, n, o)
        return o + n * T, lost


class _Unwrapper:
    """Turns a counter that wraps at 2**bits (two's complement) into an unbounded int."""

    def __init__(self, bits: int):
        self.mod = 1 << bits
        self.half = self.mod >> 1
        self.last_raw: int | None = None
        self.value = 0

    def __call__(self, raw: int) -> int:
        if self.last_raw is None:
            self.value = raw
        else:
            d = (raw - self.last_raw) % self.mod
            if d >= self.half:
                d -= self.mod
            self.value += d
        self.last_raw = raw
        return self.value


class SerialEncoderDriver(EncoderDriver):
    """Reads the line protocol on a reader thread; ``poll()`` hands over the stamped readings."""

    name = "serial"

    def __init__(self, cfg: SerialEncoderConfig, clock=time.time, opener=None, monotonic=time.monotonic):
        """clock: host wall clock (s) read when a line's newline arrives; monotonic: the clock of
        the input's health (s); opener: returns an open pyserial-like port (default:
        ``serial.serial_for_url(cfg.port, ...)``), for tests."""
        self.cfg = cfg
        self._clock = clock
        self._opener = opener
        self._queue: collections.deque[EncoderReading] = collections.deque(maxlen=cfg.queue_size)
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._left, self._right = _Unwrapper(cfg.counter_bits), _Unwrapper(cfg.counter_bits)
        self.board_clock = BoardClock(cfg.board_rate_hz, cfg.drift_ppm, cfg.max_latency_s)
        self.monitor = StreamMonitor(cfg.board_rate_hz, clock=monotonic)
        self._counts = collections.Counter({"readings": 0, "malformed": 0, "port_errors": 0})
        self._last_log = -float("inf")
        self.connected = threading.Event()
        self._thread = threading.Thread(target=self._run, name="serial-encoders", daemon=True)
        self._thread.start()

    # reader thread
    def _open(self):
        import serial

        if self._opener is not None:
            return self._opener()
        return serial.serial_for_url(self.cfg.port, baudrate=self.cfg.baudrate, timeout=self.cfg.read_timeout_s)

    def _run(self) -> None:
        import serial

        while not self._stop.is_set():
            try:
                port = self._open()
            except (serial.SerialException, OSError, ValueError) as err:
                self._count("port_errors", f"cannot open {self.cfg.port}: {err}")
                self._stop.wait(self.cfg.reopen_interval_s)
                continue
            self.connected.set()
            try:
                self._read_lines(port)
            except (serial.SerialException, OSError) as err:
                self._count("port_errors", f"{self.cfg.port} failed: {err}")
                self._stop.wait(self.cfg.reopen_interval_s)
            finally:
                self.connected.clear()
                try:
                    port.close()
                except Exception:  # noqa: BLE001
                    pass

    def _read_lines(self, port) -> None:
        buf = b""
        discarding = False  # inside an over-long line: drop up to its newline
        while not self._stop.is_set():
            chunk = port.readline(self.cfg.max_line_bytes + 1)
            if not chunk:
                continue
            arrival = self._clock()
            if discarding:
                discarding = not chunk.endswith(b"\n")
                continue
            buf += chunk
            if not buf.endswith(b"\n"):
                if len(buf) > self.cfg.max_line_bytes:
                    self._count("malformed", f"line longer than {self.cfg.max_line_bytes} B")
                    buf, discarding = b"", True
                continue  # partial line (timeout mid-line): keep reading
            line, buf = buf, b""
            self.handle_line(line, arrival)

    def handle_line(self, line: bytes, arrival_s: float) -> EncoderReading | None:
        """Parse one line whose newline arrived at ``arrival_s`` (host wall clock, s); stamp it from
        the board's seq (``BoardClock``), queue and return the reading; None if rejected."""
        try:
            seq, left, right = parse_line(line, self.cfg.counter_bits)
        except LineError as err:
            self._count("malformed", str(err))
            return None
        tx_s = 10.0 * len(line) / self.cfg.baudrate  # 8N1: 10 bits per byte
        with self._lock:
            stamped = self.board_clock.stamp(seq, arrival_s, tx_s)
            if stamped is None:  # a repeated line
                return None
            reading = EncoderReading(stamped[0], self._left(left), self._right(right))
            self._queue.append(reading)
            self._counts["readings"] += 1
        self.monitor.record(seq_ok=stamped[1] == 0)
        return reading

    def _count(self, what: str, text: str) -> None:
        with self._lock:
            self._counts[what] += 1
            now = time.monotonic()
            due = now - self._last_log >= LOG_INTERVAL_S
            if due:
                self._last_log = now
        if due:
            log.warning("serial encoders: %s (%s: %d in total)", text, what, self._counts[what])

    # node side
    def poll(self) -> list[EncoderReading]:
        with self._lock:
            out = list(self._queue)
            self._queue.clear()
        return out

    def counters(self) -> dict[str, int]:
        with self._lock:
            return {**self._counts, **self.board_clock.counts}

    def health(self, now: float | None = None) -> InputHealth:
        return self.monitor.health(now)

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=self.cfg.read_timeout_s * 5 + 1.0)


EncoderConfig = SimEncoderConfig | SerialEncoderConfig


def make_driver(cfg: EncoderConfig, transport: Transport, robot_id: str) -> EncoderDriver:
    if isinstance(cfg, SimEncoderConfig):
        return SimEncoderDriver(transport, robot_id, cfg)
    return SerialEncoderDriver(cfg)
