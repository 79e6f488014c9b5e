"""MAVLink 2 message signing for the flight-controller link (and the simulated vehicle).

Key file: 32 bytes, stored raw (32-byte file, as PX4 keeps it) or as 64 hex digits (what
``create_key_file`` writes). It must be a regular file of the current user with no group/other
permission bits (0600 or stricter), like an ssh private key; anything else is refused with a
``SigningKeyError`` naming the file. The all-zero key (MAVLink's "signing off") is refused.

Timestamps (MAVLink: 10 us ticks since 2015-01-01 UTC, strictly rising per sender stream): the
receiver drops any frame whose timestamp is not above the last one it accepted from that
(link_id, sysid, compid) stream, so a restart must never reuse one. ``TimestampStore`` keeps a
*reservation* in a file next to the key (``<key>.timestamp`` unless configured): a value above
every timestamp this process may use. At start the signer begins at max(wall clock, reservation)
and at once reserves ``reserve_s`` ahead (written atomically: temp file, fsync, rename, 0600);
``tick()`` (about 1 Hz) moves the timestamp up to the wall clock and renews the reservation before
it is reached; ``close()`` writes the exact next timestamp. A crash (SIGKILL) therefore restarts
at most ``reserve_s`` ahead, never behind; a wall clock that jumps back (no RTC) cannot lower it.
PX4 does the same with its key file (``mavlink_signing_storage.cpp``: key + timestamp, atomic
replace, max with the system time).

Incoming frames, checked in this order (``SigningGuard.check``, installed in place of pymavlink's
``MAVLink.check_signature``):
1. signature: SHA-256(key + frame without the 6 signature bytes)[:6], compared in constant time;
   a failure counts ``bad_signature``. It is checked *first* so that a forged frame cannot move a
   stream's timestamp (pymavlink 2.4.50 records the timestamp before comparing the signature,
   which lets one forged frame with a huge timestamp block the real sender);
2. replay: the timestamp must be above the stream's last accepted one; a new stream is accepted
   if it is at most ``new_stream_window_s`` (60 s, pymavlink's and the MAVLink C library's rule)
   behind our own timestamp; otherwise ``replay``;
3. then the stream's timestamp is recorded and ours raised to it (MAVLink spec).
Unsigned frames count ``unsigned``. Frames of the allow-list pass unsigned (or badly signed, as
in the MAVLink C library and pymavlink, where the accept-unsigned callback decides for both) and
count ``unsigned_allowed``. The default allow-list is PX4's: PX4-Autopilot
``src/modules/mavlink/mavlink_sign_control.cpp``, ``unsigned_messages[] = { RADIO_STATUS,
ADSB_VEHICLE, COLLISION }`` ("Always accept a few select messages even if unsigned").
Rejected frames surface as pymavlink BAD_DATA ("Invalid signature") and are dropped by the link.
"""

from __future__ import annotations

import hashlib
import hmac
import logging
import os
import secrets
import stat
import time
from collections import Counter
from pathlib import Path
from typing import Callable

from uav_agent.mavlink._pymavlink import mavlink
from uav_agent.mavlink.errors import SigningKeyError

log = logging.getLogger(__name__)

EPOCH_2015_S = 1420070400
TICKS_PER_S = 100_000  # 10 us
KEY_BYTES = 32
PX4_UNSIGNED_ALLOWLIST = frozenset({
    mavlink.MAVLINK_MSG_ID_RADIO_STATUS,
    mavlink.MAVLINK_MSG_ID_ADSB_VEHICLE,
    mavlink.MAVLINK_MSG_ID_COLLISION,
})
MAX_STREAMS = 1024  # authentic (link, sysid, compid) streams remembered; only signed frames add one
COUNTER_NAMES = ("signed_ok", "unsigned", "bad_signature", "replay", "unsigned_allowed")


def timestamp_now(clock: Callable[[], float] = time.time) -> int:
    """The MAVLink signing timestamp of wall-clock time ``clock()`` (10 us ticks since 2015)."""
    return max(0, int((clock() - EPOCH_2015_S) * TICKS_PER_S))


def _check_private_file(p: Path, what: str) -> os.stat_result:
    try:
        st = p.stat()
    except FileNotFoundError:
        raise SigningKeyError(f"{what} not found: {p}") from None
    except OSError as err:
        raise SigningKeyError(f"cannot read {what} {p}: {err.strerror}") from None
    if not stat.S_ISREG(st.st_mode):
        raise SigningKeyError(f"{what} {p} is not a regular file")
    if st.st_mode & 0o077:
        raise SigningKeyError(f"{what} {p} is accessible by group/others (mode {stat.S_IMODE(st.st_mode):04o}); "
                              f"run: chmod 600 {p}")
    if hasattr(os, "getuid") and st.st_uid != os.getuid():
        raise SigningKeyError(f"{what} {p} is owned by uid {st.st_uid}, not by this user")
    return st


def load_key(path: str | os.PathLike) -> bytes:
    """The 32-byte signing key in ``path`` (raw 32 bytes or 64 hex digits), checked as above."""
    p = Path(path)
    st = _check_private_file(p, "signing key file")
    if st.st_size > 1024:
        raise SigningKeyError(f"signing key file {p} is {st.st_size} bytes; expected 32 raw bytes or 64 hex digits")
    data = p.read_bytes()
    if len(data) == KEY_BYTES:
        key = data
    else:
        text = data.strip()
        try:
            key = bytes.fromhex(text.decode("ascii"))
        except (UnicodeDecodeError, ValueError):
            key = b""
        if len(key) != KEY_BYTES:
            raise SigningKeyError(f"signing key file {p} must hold 32 raw bytes or 64 hex digits")
    if key == bytes(KEY_BYTES):
        raise SigningKeyError(f"signing key file {p} holds the all-zero key (which disables signing)")
    return key


def create_key_file(path: str | os.PathLike, key: bytes | None = None) -> bytes:
    """Write a new key (random unless given) as 64 hex digits to ``path``, mode 0600; refuses to
    overwrite an existing file. Returns the key."""
    key = secrets.token_bytes(KEY_BYTES) if key is None else bytes(key)
    if len(key) != KEY_BYTES or key == bytes(KEY_BYTES):
        raise SigningKeyError("a signing key is 32 bytes, not all zero")
    p = Path(path)
    try:
        fd = os.open(p, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    except FileExistsError:
        raise SigningKeyError(f"signing key file {p} exists; refusing to overwrite it") from None
    except OSError as err:
        raise SigningKeyError(f"cannot create signing key file {p}: {err.strerror}") from None
    try:
        os.fchmod(fd, 0o600)
        os.write(fd, key.hex().encode("ascii") + b"\n")
        os.fsync(fd)
    finally:
        os.close(fd)
    return key


def default_timestamp_path(key_path: str | os.PathLike, role: str = "") -> Path:
    """``<key>.timestamp`` (or ``<key>.<role>.timestamp`` when two processes share a key file)."""
    p = Path(key_path)
    return p.with_name(p.name + (f".{role}" if role else "") + ".timestamp")


class TimestampStore:
    """A file holding one decimal integer: a signing timestamp above every one already used."""

    def __init__(self, path: str | os.PathLike):
        self.path = Path(path)

    def load(self) -> int:
        """The stored value, 0 if the file does not exist yet; a malformed or unsafe file is an error."""
        if not self.path.exists():
            return 0
        _check_private_file(self.path, "signing timestamp file")
        text = self.path.read_text(encoding="ascii", errors="replace").strip()
        if not text.isdigit() or len(text) > 20:
            raise SigningKeyError(f"signing timestamp file {self.path} does not hold a timestamp: {text[:30]!r}")
        return int(text)

    def save(self, value: int) -> None:
        """Atomically replace the file with ``value`` (temp file, fsync, rename; mode 0600)."""
        tmp = self.path.with_name(self.path.name + ".tmp")
        fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
        try:
            os.fchmod(fd, 0o600)
            os.write(fd, f"{int(value)}\n".encode("ascii"))
            os.fsync(fd)
        finally:
            os.close(fd)
        os.replace(tmp, self.path)


class SigningGuard:
    """Signs a pymavlink ``MAVLink`` object's outgoing frames and vets incoming ones (see module).

    ``attach(mav)`` once; ``tick()`` about once a second and ``close()`` at the end, each with the
    caller's I/O lock held (they touch ``mav.signing``). ``counters()``: COUNTER_NAMES.
    """

    def __init__(
        self,
        key: bytes,
        store: TimestampStore | None,
        allow_unsigned: frozenset[int] = PX4_UNSIGNED_ALLOWLIST,
        link_id: int = 0,
        reserve_s: float = 60.0,
        new_stream_window_s: float = 60.0,
        clock: Callable[[], float] = time.time,
    ):
        if len(key) != KEY_BYTES:
            raise SigningKeyError("a signing key is 32 bytes")
        if not 0 <= link_id <= 255:
            raise SigningKeyError(f"signing link_id must be 0..255, got {link_id}")
        self.key = bytes(key)
        self.store = store
        self.allow_unsigned = frozenset(allow_unsigned)
        self.link_id = int(link_id)
        self.reserve_ticks = int(reserve_s * TICKS_PER_S)
        self.window_ticks = int(new_stream_window_s * TICKS_PER_S)
        self._clock = clock
        self._streams: dict[tuple[int, int, int], int] = {}
        self._counts: Counter[str] = Counter({k: 0 for k in COUNTER_NAMES})
        self._pending: str | None = None
        self._reserved = 0
        self.mav = None

    # ---------------------------------------------------------------- outgoing
    def attach(self, mav) -> None:
        """Enable signing on ``mav`` (a pymavlink ``MAVLink``): key, first timestamp (max of wall
        clock and the stored reservation), our checker and the allow-list callback."""
        stored = self.store.load() if self.store is not None else 0
        start = max(timestamp_now(self._clock), stored)
        s = mav.signing
        s.secret_key = self.key
        s.sign_outgoing = True
        s.link_id = self.link_id
        s.timestamp = start
        s.allow_unsigned_callback = self._allow
        mav.check_signature = self.check  # instance attribute shadows pymavlink's method
        self.mav = mav
        self._reserve(start)

    def attach_receiver(self, mav) -> None:
        """Vet the incoming frames parsed by a second, receive-only ``MAVLink`` object with this
        guard (same streams, counters and allow-list); ``attach`` must have been called first."""
        s = mav.signing
        s.secret_key = self.key
        s.sign_outgoing = False
        s.allow_unsigned_callback = self._allow
        mav.check_signature = self.check

    def _reserve(self, ts: int) -> None:
        if self.store is None:
            return
        self._reserved = ts + self.reserve_ticks
        try:
            self.store.save(self._reserved)
        except OSError as err:  # keep flying; a restart may then need the wall clock to be ahead
            log.error("cannot write the signing timestamp file %s: %s", self.store.path, err)

    def tick(self) -> None:
        """Raise the outgoing timestamp to the wall clock; renew the reservation when half used."""
        s = self.mav.signing
        s.timestamp = max(s.timestamp, timestamp_now(self._clock))
        if self.store is not None and s.timestamp + self.reserve_ticks // 2 >= self._reserved:
            self._reserve(s.timestamp)

    def close(self) -> None:
        """Persist the exact next timestamp (every used one is below it)."""
        if self.store is not None and self.mav is not None:
            try:
                self.store.save(max(self.mav.signing.timestamp, 1))
            except OSError as err:
                log.error("cannot write the signing timestamp file %s: %s", self.store.path, err)

    @property
    def timestamp(self) -> int:
        """The next outgoing timestamp."""
        return self.mav.signing.timestamp

    # ---------------------------------------------------------------- incoming
    def check(self, msgbuf: bytearray, src_system: int, src_component: int) -> bool:
        """pymavlink's ``check_signature`` contract: True accepts the signed frame ``msgbuf``."""
        expected = hashlib.sha256(self.key + bytes(msgbuf[:-6])).digest()[:6]
        if not hmac.compare_digest(bytes(msgbuf[-6:]), expected):
            self._pending = "bad_signature"
            return False
        link_id = msgbuf[-13]
        ts = int.from_bytes(bytes(msgbuf[-12:-6]), "little")
        stream = (link_id, src_system, src_component)
        last = self._streams.get(stream)
        own = self.mav.signing.timestamp if self.mav is not None else 0
        if (last is not None and ts <= last) or (last is None and ts + self.window_ticks < own):
            self._pending = "replay"
            return False
        if last is None and len(self._streams) >= MAX_STREAMS:
            self._streams.pop(next(iter(self._streams)))
        self._streams[stream] = ts
        if self.mav is not None:
            self.mav.signing.timestamp = max(own, ts)
        self._counts["signed_ok"] += 1
        return True

    def _allow(self, _mav, msg_id: int) -> bool:
        reason, self._pending = self._pending or "unsigned", None
        if msg_id in self.allow_unsigned:
            self._counts["unsigned_allowed"] += 1
            return True
        self._counts[reason] += 1
        return False

    def counters(self) -> dict[str, int]:
        return dict(self._counts)
