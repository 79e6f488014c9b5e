"""MAVLink 2 signing: key files, accepted / rejected frames with their counters, timestamp persistence."""

import os
import stat
import time

import pytest

from uav_agent.mavlink._pymavlink import mavlink
from uav_agent.mavlink.errors import SigningKeyError
from uav_agent.mavlink.signing import (
    PX4_UNSIGNED_ALLOWLIST, TICKS_PER_S, SigningGuard, TimestampStore, create_key_file, default_timestamp_path,
    load_key, timestamp_now,
)

KEY = bytes(range(1, 33))
OTHER_KEY = bytes(range(101, 133))


class Sink:
    def __init__(self):
        self.frames = []

    def write(self, buf):
        self.frames.append(bytes(buf))


def sender(tmp_path, key=KEY, name="tx", clock=time.time, sysid=1):
    mav = mavlink.MAVLink(Sink(), srcSystem=sysid, srcComponent=1)
    guard = None
    if key is not None:
        guard = SigningGuard(key, TimestampStore(tmp_path / f"{name}.timestamp"), clock=clock)
        guard.attach(mav)
    return mav, guard


def receiver(tmp_path, key=KEY):
    mav = mavlink.MAVLink(None, srcSystem=2, srcComponent=191)
    mav.robust_parsing = True
    guard = SigningGuard(key, TimestampStore(tmp_path / "rx.timestamp"))
    guard.attach(mav)
    return mav, guard


def heartbeat(mav):
    mav.send(mav.heartbeat_encode(mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_PX4, 0, 0, 3))
    return mav.file.frames[-1]


def parse(rx, frame):
    return [m.get_type() for m in rx.parse_buffer(frame) or []]


def fix_crc(frame: bytes) -> bytes:
    """Recompute the CRC of a (modified) MAVLink 2 frame, keeping its signature block."""
    b = bytearray(frame)
    plen, msgid = b[1], b[7] | b[8] << 8 | b[9] << 16
    crc = mavlink.x25crc(bytes(b[1:10 + plen]))
    crc.accumulate(bytes([mavlink.mavlink_map[msgid].crc_extra]))
    b[10 + plen:12 + plen] = crc.crc.to_bytes(2, "little")
    return bytes(b)


# ------------------------------------------------------------------ key files


def test_key_file_created_0600_and_loaded(tmp_path):
    p = tmp_path / "fc.key"
    key = create_key_file(p)
    assert stat.S_IMODE(p.stat().st_mode) == 0o600
    assert load_key(p) == key and len(key) == 32
    with pytest.raises(SigningKeyError, match="exists"):
        create_key_file(p)
    raw = tmp_path / "raw.key"
    raw.write_bytes(KEY)
    raw.chmod(0o600)
    assert load_key(raw) == KEY


@pytest.mark.parametrize("mode", [0o644, 0o640, 0o604, 0o660])
def test_group_or_world_accessible_key_refused(tmp_path, mode):
    p = tmp_path / "k"
    create_key_file(p)
    p.chmod(mode)
    with pytest.raises(SigningKeyError, match="chmod 600"):
        load_key(p)


def test_bad_key_files_refused(tmp_path):
    with pytest.raises(SigningKeyError, match="not found"):
        load_key(tmp_path / "missing.key")
    for content, why in ((b"abc", "32 raw bytes"), (b"00" * 32, "all-zero"), (b"zz" * 32, "32 raw bytes")):
        p = tmp_path / f"bad{len(content)}{why[:3]}"
        p.write_bytes(content)
        p.chmod(0o600)
        with pytest.raises(SigningKeyError, match=why):
            load_key(p)
    d = tmp_path / "dir.key"
    d.mkdir(mode=0o700)
    with pytest.raises(SigningKeyError, match="not a regular file"):
        load_key(d)


# ------------------------------------------------------------------ frames


def test_signed_frames_accepted(tmp_path):
    tx, _ = sender(tmp_path)
    rx, g = receiver(tmp_path)
    for _ in range(3):
        assert parse(rx, heartbeat(tx)) == ["HEARTBEAT"]
    assert g.counters()["signed_ok"] == 3


def test_unsigned_frames_rejected_and_counted(tmp_path):
    tx, _ = sender(tmp_path, key=None)
    rx, g = receiver(tmp_path)
    assert parse(rx, heartbeat(tx)) == ["BAD_DATA"]
    tx.send(tx.command_long_encode(1, 1, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0))
    assert parse(rx, tx.file.frames[-1]) == ["BAD_DATA"]
    assert g.counters()["unsigned"] == 2 and g.counters()["signed_ok"] == 0


def test_tampered_and_wrong_key_frames_rejected(tmp_path):
    tx, _ = sender(tmp_path)
    rx, g = receiver(tmp_path)
    frame = heartbeat(tx)
    bad_sig = frame[:-1] + bytes([frame[-1] ^ 0xFF])
    assert parse(rx, bad_sig) == ["BAD_DATA"]
    payload_changed = bytearray(frame)
    payload_changed[10] ^= 0x01  # a payload byte, CRC recomputed: only the signature can tell
    assert parse(rx, fix_crc(bytes(payload_changed))) == ["BAD_DATA"]
    other, _ = sender(tmp_path, key=OTHER_KEY, name="other", sysid=7)
    assert parse(rx, heartbeat(other)) == ["BAD_DATA"]
    assert g.counters()["bad_signature"] == 3
    assert parse(rx, frame) == ["HEARTBEAT"]  # the untouched original still passes


def test_replayed_frames_rejected_and_counted(tmp_path):
    tx, _ = sender(tmp_path)
    rx, g = receiver(tmp_path)
    first, second = heartbeat(tx), heartbeat(tx)
    assert parse(rx, first) == ["HEARTBEAT"]
    assert parse(rx, second) == ["HEARTBEAT"]
    assert parse(rx, first) == ["BAD_DATA"]  # older than the stream's last timestamp
    assert parse(rx, second) == ["BAD_DATA"]  # equal: not strictly rising
    assert g.counters()["replay"] == 2


def test_stale_new_stream_rejected(tmp_path):
    hour_ago = time.time() - 3600
    tx, _ = sender(tmp_path, clock=lambda: hour_ago, name="old")
    (tmp_path / "old.timestamp").unlink()
    frame = heartbeat(tx)  # signed an hour ago (e.g. recorded then)
    rx, g = receiver(tmp_path)
    assert parse(rx, frame) == ["BAD_DATA"]
    assert g.counters()["replay"] == 1


def test_forged_future_timestamp_does_not_block_the_real_sender(tmp_path):
    tx, _ = sender(tmp_path)
    rx, g = receiver(tmp_path)
    assert parse(rx, heartbeat(tx)) == ["HEARTBEAT"]
    forger = mavlink.MAVLink(Sink(), srcSystem=1, srcComponent=1)  # same stream ids, wrong key, far future
    fg = SigningGuard(OTHER_KEY, None)
    fg.attach(forger)
    forger.signing.timestamp += 1000 * TICKS_PER_S
    assert parse(rx, heartbeat(forger)) == ["BAD_DATA"]
    assert parse(rx, heartbeat(tx)) == ["HEARTBEAT"]
    assert g.counters()["bad_signature"] == 1


def test_px4_allow_list_passes_unsigned(tmp_path):
    assert {mavlink.MAVLINK_MSG_ID_RADIO_STATUS, mavlink.MAVLINK_MSG_ID_ADSB_VEHICLE,
            mavlink.MAVLINK_MSG_ID_COLLISION} == PX4_UNSIGNED_ALLOWLIST
    tx, _ = sender(tmp_path, key=None)
    rx, g = receiver(tmp_path)
    tx.send(tx.radio_status_encode(200, 190, 50, 10, 12, 0, 0))
    assert parse(rx, tx.file.frames[-1]) == ["RADIO_STATUS"]
    assert parse(rx, heartbeat(tx)) == ["BAD_DATA"]
    assert g.counters()["unsigned_allowed"] == 1 and g.counters()["unsigned"] == 1


# ------------------------------------------------------------------ timestamps


def last_timestamp(frame: bytes) -> int:
    return int.from_bytes(frame[-12:-6], "little")


def test_timestamp_persists_across_reopen(tmp_path):
    tx, g = sender(tmp_path)
    used = [last_timestamp(heartbeat(tx)) for _ in range(50)]
    assert used == sorted(used) and len(set(used)) == 50
    g.close()
    stored = TimestampStore(tmp_path / "tx.timestamp").load()
    assert stored > used[-1]
    assert stat.S_IMODE((tmp_path / "tx.timestamp").stat().st_mode) == 0o600
    # restart with the wall clock an hour behind (no RTC): still above every used timestamp
    tx2, _ = sender(tmp_path, clock=lambda: time.time() - 3600)
    assert last_timestamp(heartbeat(tx2)) > used[-1]


def test_timestamp_reservation_survives_a_crash(tmp_path):
    tx, g = sender(tmp_path)
    used = [last_timestamp(heartbeat(tx)) for _ in range(20)]
    # no close(): the process died; a restart with a clock set back must not reuse timestamps
    tx2, _ = sender(tmp_path, clock=lambda: time.time() - 3600)
    first = last_timestamp(heartbeat(tx2))
    assert first > used[-1]
    rx, gr = receiver(tmp_path)
    assert parse(rx, bytes(tx.file.frames[-1])) == ["HEARTBEAT"]
    assert parse(rx, bytes(tx2.file.frames[-1])) == ["HEARTBEAT"]  # the restarted stream continues


def test_tick_follows_the_wall_clock_and_renews_the_reservation(tmp_path):
    now = [time.time()]
    tx, g = sender(tmp_path, clock=lambda: now[0])
    store = TimestampStore(tmp_path / "tx.timestamp")
    first_reservation = store.load()
    now[0] += 45.0  # past half of the 60 s reservation
    g.tick()
    assert g.timestamp >= timestamp_now(lambda: now[0])
    assert store.load() > first_reservation >= g.timestamp - 45 * TICKS_PER_S


def test_malformed_or_unsafe_timestamp_file_refused(tmp_path):
    p = tmp_path / "t"
    p.write_text("not a number\n")
    p.chmod(0o600)
    with pytest.raises(SigningKeyError, match="does not hold"):
        TimestampStore(p).load()
    p.write_text("123\n")
    p.chmod(0o644)
    with pytest.raises(SigningKeyError, match="group/others"):
        TimestampStore(p).load()
    assert default_timestamp_path(tmp_path / "fc.key").name == "fc.key.timestamp"
    assert default_timestamp_path(tmp_path / "fc.key", "vehicle").name == "fc.key.vehicle.timestamp"
    assert os.path.exists(p)
