"""Wheel-encoder drivers behind one interface.

``EncoderDriver.poll()`` returns the readings that arrived since the last call, oldest first, as
``ugv_agent.odometry.EncoderReading`` (stamp_s wall clock s, cumulative ticks). Two drivers:

- ``SimEncoderDriver``: the simulator's ticks over the transport (``copa sim ugv`` publishes
  ``WheelEncoderTicks`` on ``copa/<fleet>/ugv/<id>/encoders``); stamps are the simulator's
  sampling times. Malformed payloads are counted by the subscription.
- ``SerialEncoderDriver``: a microcontroller on a serial line (pyserial; any pyserial URL:
  ``/dev/ttyACM0``, ``loop://``, ``socket://host:port``), each line timestamped on arrival.

Serial line protocol (ASCII, one reading per line, NMEA-style)::

    $ENC,<seq>,<left_ticks>,<right_ticks>*<CS>\\r\\n

- ``seq``: the board's counter, decimal, incremented per line, modulo 65536 (lost lines show as
  gaps, counted in ``seq_gaps``);
- ``left_ticks`` / ``right_ticks``: cumulative quadrature counts, signed decimal, positive =
  forward wheel rotation; the board's counters may wrap at ``counter_bits`` (two's complement):
  the driver unwraps them into unbounded Python ints;
- ``CS``: two hex digits, XOR of every byte between ``$`` and ``*`` (exclusive);
- ``\\r`` is optional; lines longer than ``max_line_bytes`` or failing any check are dropped and
  counted in ``malformed`` (never raised);
- the board sends at a fixed rate (e.g. 50 Hz, ``OdometryConfig.sample_rate_hz``); the driver
  stamps each line with ``time.time()`` when its ``\\n`` arrives (one reader thread).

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

    def close(self) -> None:  # noqa: B027 - optional
        pass


# --------------------------------------------------------------------------------------------
# Simulator (over the transport)
# --------------------------------------------------------------------------------------------


class SimEncoderConfig(StrictModel):
    """Ticks from ``copa sim ugv`` over the transport; ``queue_size``: readings kept between polls."""

    kind: Literal["sim"] = "sim"
    queue_size: int = Field(64, gt=0)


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
        return {"readings": self._readings, "malformed": c["decode_errors"], "seq_errors": c["seq_errors"],
                "seq_gaps": c["seq_gaps"]}

    def close(self) -> None:
        self.sub.close()


# --------------------------------------------------------------------------------------------
# Serial line
# --------------------------------------------------------------------------------------------


class SerialEncoderConfig(StrictModel):
    """A board speaking the line protocol of this module's docstring."""

    kind: Literal["serial"] = "serial"
    port: str = Field("/dev/ttyACM0", description="device path or pyserial URL")
    baudrate: int = Field(115200, gt=0)
    read_timeout_s: float = Field(0.1, gt=0.0, description="readline timeout (bounds shutdown time)")
    reopen_interval_s: float = Field(1.0, gt=0.0, description="retry period after the port fails")
    counter_bits: int = Field(32, ge=8, le=64, description="width of the board's tick counters")
    max_line_bytes: int = Field(128, gt=8)
    queue_size: int = Field(256, gt=0)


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


def parse_line(line: bytes) -> tuple[int, int, int]:
    """(seq, left_ticks, right_ticks) of one line (with or without its terminator); LineError else."""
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
    return seq, left, right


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

    def __init__(self, cfg: SerialEncoderConfig, clock=time.time, opener=None):
        """clock: s, stamps lines on arrival; opener: returns an open pyserial-like port (default:
        ``serial.serial_for_url(cfg.port, ...)``), for tests."""
        self.cfg = cfg
        self._clock = clock
        self._opener = opener
        self._queue: collections.deque[EncoderReading] = collections.deque(maxlen=cfg.queue_size)
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._left, self._right = _Unwrapper(cfg.counter_bits), _Unwrapper(cfg.counter_bits)
        self._last_seq: int | None = None
        self._counts = collections.Counter({"readings": 0, "malformed": 0, "seq_gaps": 0, "port_errors": 0})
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
            stamp = self._clock()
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
            self.handle_line(line, stamp)

    def handle_line(self, line: bytes, stamp_s: float) -> EncoderReading | None:
        """Parse one line received at ``stamp_s`` (s); queue and return the reading, None if bad."""
        try:
            seq, left, right = parse_line(line)
        except LineError as err:
            self._count("malformed", str(err))
            return None
        with self._lock:
            if self._last_seq is not None:
                gap = (seq - self._last_seq - 1) % SEQ_MODULUS
                self._counts["seq_gaps"] += gap
            self._last_seq = seq
            reading = EncoderReading(stamp_s, self._left(left), self._right(right))
            self._queue.append(reading)
            self._counts["readings"] += 1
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
            return dict(self._counts)

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=self.cfg.read_timeout_s * 5 + 1.0)


EncoderConfig = SimEncoderConfig | SerialEncoderConfig


def make_driver(cfg: EncoderConfig, transport: Transport, robot_id: str) -> EncoderDriver:
    if isinstance(cfg, SimEncoderConfig):
        return SimEncoderDriver(transport, robot_id, cfg)
    return SerialEncoderDriver(cfg)
