"""The simulated vehicle's MAVLink 2 endpoint over UDP, as PX4 SITL's offboard instance.

One non-blocking UDP socket bound to ``listen_host:listen_port``. Every frame goes to
``send_to`` (the offboard computer, 127.0.0.1:14540 by default) and to every peer that sent us an
accepted frame in the last ``peer_timeout_s`` (at most ``max_peers``): "answers whoever talks to
it", as PX4 does for a GCS. A frame that fails signing never makes its sender a peer.

Signing (optional key file): outgoing frames signed, incoming vetted by the same
``uav_agent.mavlink.signing.SigningGuard`` as the agent's link (PX4's unsigned allow-list).
Each datagram is parsed on its own; a truncated frame left over is dropped and counted.

Every accepted message carries its arrival time (``rx_wall_s``, wall clock, s): the kernel's
receive timestamp (``SO_TIMESTAMPNS``) where the platform has it, so a vehicle loop that polls late
still measures the stream as it arrived (the setpoint-gap record), else the time of the poll.
Linux turns receive timestamps on lazily (deferred work after the socket asks), so the datagrams
of the first moments after the endpoint opens may be stamped when they are read.
"""

from __future__ import annotations

import errno
import logging
import socket
import struct
import sys
import time
from collections import Counter
from typing import Callable

from sim.vehicle.config import EndpointConfig
from uav_agent.mavlink._pymavlink import mavlink
from uav_agent.mavlink.errors import LinkError
from uav_agent.mavlink.signing import SigningGuard, TimestampStore, default_timestamp_path, load_key

log = logging.getLogger(__name__)

MAX_DATAGRAMS_PER_POLL = 512
UDP_MAX = 65535
LOG_INTERVAL_S = 5.0
# Linux's SO_TIMESTAMPNS (= SCM_TIMESTAMPNS; 35 on x86 and ARM), which Python's socket module does not
# name; elsewhere the poll time is used
_SO_TIMESTAMPNS = getattr(socket, "SO_TIMESTAMPNS", 35 if sys.platform.startswith("linux") else None)
_TIMESPEC = struct.Struct("@ll")  # struct timespec: tv_sec, tv_nsec


def rx_wall_s(msg) -> float | None:
    """The arrival time (wall clock, s) the endpoint gave ``msg``; None for a message from elsewhere."""
    return getattr(msg, "_rx_wall_s", None)


class EndpointError(LinkError):
    """The vehicle's UDP endpoint cannot be opened (address in use, not local, bad key file)."""


class MavlinkEndpoint:
    """UDP + pymavlink for the simulated vehicle (module docstring). Single-threaded: the vehicle
    loop calls ``poll()``, ``send()`` and ``tick()``."""

    def __init__(self, cfg: EndpointConfig, clock: Callable[[], float] = time.monotonic):
        self.cfg = cfg
        self._clock = clock
        self._counts: Counter[str] = Counter({k: 0 for k in (
            "datagrams", "messages", "bad_crc", "bad_data", "truncated", "send_errors", "peers_dropped")})
        self._last_log: dict[str, float] = {}
        try:
            self.out_addr = (socket.gethostbyname(cfg.send_to_host), cfg.send_to_port)
        except OSError as err:
            raise EndpointError(f"cannot resolve --mavlink-out host {cfg.send_to_host!r}: {err}") from None
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            sock.bind((cfg.listen_host, cfg.listen_port))
        except OSError as err:
            sock.close()
            raise EndpointError(f"cannot listen on udp {cfg.listen_host}:{cfg.listen_port}: {err.strerror}") from None
        sock.setblocking(False)
        self._kernel_stamps = False
        if _SO_TIMESTAMPNS is not None:
            try:
                sock.setsockopt(socket.SOL_SOCKET, _SO_TIMESTAMPNS, 1)
                self._kernel_stamps = True
            except OSError:
                pass
        self.sock = sock
        self.listen_addr = sock.getsockname()
        self.peers: dict[tuple[str, int], float] = {}
        self.mav = mavlink.MAVLink(self, srcSystem=cfg.system_id, srcComponent=cfg.component_id)
        self.guard: SigningGuard | None = None
        if cfg.signing_key_file is not None:
            try:
                key = load_key(cfg.signing_key_file)
                ts = cfg.signing_timestamp_file or default_timestamp_path(cfg.signing_key_file, "vehicle")
                self.guard = SigningGuard(key, TimestampStore(ts), link_id=cfg.signing_link_id)
                self.guard.attach(self.mav)
            except LinkError:
                sock.close()
                raise
        self.rx = self._parser()

    def _parser(self):
        p = mavlink.MAVLink(None, srcSystem=self.cfg.system_id, srcComponent=self.cfg.component_id)
        p.robust_parsing = True
        if self.guard is not None:
            self.guard.attach_receiver(p)
        return p

    # ---------------------------------------------------------------- sending
    def write(self, buf: bytes) -> None:
        """pymavlink's file interface: one frame to send_to and to every live peer."""
        targets = [self.out_addr] + [a for a in self.peers if a != self.out_addr]
        for addr in targets:
            try:
                self.sock.sendto(buf, addr)
            except OSError as err:
                if err.errno not in (errno.ECONNREFUSED, errno.EAGAIN):
                    self._count("send_errors", f"send to {addr} failed: {err.strerror}")

    def send(self, msg) -> None:
        self.mav.send(msg)

    # ---------------------------------------------------------------- receiving
    def _receive(self) -> tuple[bytes, tuple[str, int], float]:
        """One datagram, its sender and its arrival time (module docstring); raises as recvfrom."""
        if not self._kernel_stamps:
            data, addr = self.sock.recvfrom(UDP_MAX)
            return data, addr, time.time()
        data, ancdata, _, addr = self.sock.recvmsg(UDP_MAX, socket.CMSG_SPACE(_TIMESPEC.size))
        for level, kind, payload in ancdata:
            if level == socket.SOL_SOCKET and kind == _SO_TIMESTAMPNS and len(payload) >= _TIMESPEC.size:
                sec, nsec = _TIMESPEC.unpack_from(payload)
                return data, addr, sec + 1e-9 * nsec
        return data, addr, time.time()

    def poll(self) -> list[tuple[object, tuple[str, int]]]:
        """Every accepted message that arrived since the last call, with its sender's address."""
        out = []
        for _ in range(MAX_DATAGRAMS_PER_POLL):
            try:
                data, addr, t_rx = self._receive()
            except (BlockingIOError, InterruptedError):
                break
            except OSError as err:
                if err.errno == errno.ECONNREFUSED:  # ICMP from a port nobody listens on
                    continue
                self._count("bad_data", f"receive failed: {err.strerror}")
                break
            self._counts["datagrams"] += 1
            try:
                msgs = self.rx.parse_buffer(data) or []
            except Exception as err:  # noqa: BLE001 - pymavlink raises MAVError on some garbage
                self._count("bad_data", f"unparsable datagram from {addr}: {err}")
                self.rx = self._parser()
                continue
            if self.rx.buf_len() > 0:
                self._count("truncated", f"truncated frame from {addr}")
                self.rx = self._parser()
            accepted = False
            for m in msgs:
                t = m.get_type()
                if t == "BAD_DATA":
                    reason = str(getattr(m, "reason", ""))
                    if "CRC" in reason:
                        self._count("bad_crc", f"bad CRC from {addr}")
                    elif "signature" not in reason:  # signing rejections are counted by the guard
                        self._count("bad_data", f"{reason[:60]} from {addr}")
                    continue
                accepted = True
                self._counts["messages"] += 1
                m._rx_wall_s = t_rx
                out.append((m, addr))
            if accepted:
                self._note_peer(addr)
        return out

    def _note_peer(self, addr: tuple[str, int]) -> None:
        if addr == self.out_addr:
            return
        if addr not in self.peers and len(self.peers) >= self.cfg.max_peers:
            oldest = min(self.peers, key=self.peers.get)
            self.peers.pop(oldest)
            self._counts["peers_dropped"] += 1
        if addr not in self.peers:
            log.info("vehicle: new MAVLink peer %s:%d", *addr)
        self.peers[addr] = self._clock()

    def tick(self) -> None:
        """About 1 Hz: forget silent peers, renew the signing timestamp."""
        now = self._clock()
        for a in [a for a, t in self.peers.items() if now - t > self.cfg.peer_timeout_s]:
            self.peers.pop(a)
        if self.guard is not None:
            self.guard.tick()

    def _count(self, what: str, text: str) -> None:
        self._counts[what] += 1
        now = time.monotonic()
        if now - self._last_log.get(what, -1e9) >= LOG_INTERVAL_S:
            self._last_log[what] = now
            log.warning("vehicle mavlink: %s (%s: %d in total)", text, what, self._counts[what])

    def counters(self) -> dict[str, int]:
        out = dict(self._counts)
        if self.guard is not None:
            out.update(self.guard.counters())
        return out

    def close(self) -> None:
        if self.guard is not None:
            self.guard.close()
        try:
            self.sock.close()
        except OSError:
            pass
