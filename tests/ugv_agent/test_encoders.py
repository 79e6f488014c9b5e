"""ugv_agent.encoders: the serial line protocol, the board clock (stamps from the board's
sequence and period, not arrival), and the serial driver over a real pty pair and pyserial's
loop:// URL (malformed lines counted, counters unwrapped, stalls and gaps)."""

import os
import time

import pytest

from ugv_agent.encoders import (
    BoardClock,
    LineError,
    SerialEncoderConfig,
    SerialEncoderDriver,
    _Unwrapper,
    format_line,
    nmea_checksum,
    parse_line,
)
from sim.loopback import wait_until

WAIT_S = 3.0


def test_format_parse_round_trip_and_documented_example():
    line = format_line(17, 20480, -1024)
    assert line == b"$ENC,17,20480,-1024*" + nmea_checksum("ENC,17,20480,-1024").encode() + b"\r\n"
    assert parse_line(line) == (17, 20480, -1024)
    assert parse_line(line.rstrip(b"\r\n")) == (17, 20480, -1024)
    assert format_line(65537, 0, 0).startswith(b"$ENC,1,")  # seq modulo 65536


@pytest.mark.parametrize("bad", [
    b"$ENC,1,2,3*00\n",            # bad checksum
    b"ENC,1,2,3*2B\n",             # no $
    b"$ENC,1,2,3\n",               # no checksum
    b"\xff\xfe\n",                 # not ASCII
    b"$ENC,1,2*" + nmea_checksum("ENC,1,2").encode() + b"\n",          # missing field
    b"$ODO,1,2,3*" + nmea_checksum("ODO,1,2,3").encode() + b"\n",      # other sentence
    b"$ENC,1,x,3*" + nmea_checksum("ENC,1,x,3").encode() + b"\n",      # non-integer
    b"$ENC,70000,1,3*" + nmea_checksum("ENC,70000,1,3").encode() + b"\n",  # seq range
])
def test_bad_lines_raise_line_error(bad):
    with pytest.raises(LineError):
        parse_line(bad)


def test_unwrap_32_bit_counters():
    u = _Unwrapper(32)
    assert u(2**31 - 2) == 2**31 - 2
    assert u(-(2**31) + 1) == 2**31 + 1  # wrapped forward by 3
    assert u(2**31 - 1) == 2**31 - 1  # and back by 2


def open_pty():
    master, slave = os.openpty()
    return master, slave, os.ttyname(slave)


def test_serial_driver_over_a_pty_stamps_from_the_board_and_counts_bad_lines():
    master, slave, path = open_pty()
    period = 0.02
    drv = SerialEncoderDriver(SerialEncoderConfig(port=path, baudrate=115200, read_timeout_s=0.05,
                                                  board_rate_hz=1.0 / period))
    try:
        assert drv.connected.wait(WAIT_S)
        t_before = time.time() - 0.01  # a stamp is its line's arrival less its transmission time
        os.write(master, format_line(0, 100, 200))
        os.write(master, b"$ENC,1,2,3*00\r\n")  # bad checksum: dropped, counted
        os.write(master, b"noise without newline " * 8 + b"\n")  # too long / not protocol
        time.sleep(2 * period)
        os.write(master, format_line(2, 110, 190))  # seq 1 lost
        time.sleep(period)
        os.write(master, format_line(3, 120, 180)[:10])  # half a line, rest later
        assert wait_until(lambda: drv.counters()["readings"] >= 2, WAIT_S)
        os.write(master, format_line(3, 120, 180)[10:])
        assert wait_until(lambda: drv.counters()["readings"] >= 3, WAIT_S)
        got = drv.poll()
        assert [(r.left_ticks, r.right_ticks) for r in got] == [(100, 200), (110, 190), (120, 180)]
        assert all(t_before <= r.stamp_s <= time.time() for r in got)
        # the board's spacing: seq 0 -> 2 -> 3 is 2 T, then T (to the few ms by which the first
        # line's arrival was late; BoardClock's unit tests show the exact spacing)
        assert got[1].stamp_s - got[0].stamp_s == pytest.approx(2 * period, abs=0.01)
        assert got[2].stamp_s - got[1].stamp_s == pytest.approx(period, abs=0.01)
        c = drv.counters()
        assert c["malformed"] == 2 and c["seq_gaps"] == 1 and c["board_restarts"] == 0
        assert drv.poll() == []
        assert drv.health().alive
    finally:
        drv.close()
        os.close(master)
        os.close(slave)


T = 0.02


def board_run(clock, seqs_arrivals, tx=0.0):
    return [clock.stamp(seq % 65536, arrival, tx) for seq, arrival in seqs_arrivals]


def test_board_clock_gives_lines_bunched_by_a_stall_their_true_spacing():
    clock = BoardClock(1.0 / T)
    latency = 0.003
    rows = [(k, k * T + latency + (0.002 if k % 3 else 0.0)) for k in range(50)]  # jittery arrivals
    stall_end = 50 * T + 0.3  # the host did not read for 0.3 s: 15 lines arrive at once
    rows += [(k, stall_end + 1e-5 * (k - 50)) for k in range(50, 65)]
    rows += [(k, k * T + latency) for k in range(65, 100)]
    out = board_run(clock, rows)
    stamps = [s for s, _ in out]
    steps = [b - a for a, b in zip(stamps, stamps[1:])]
    # every step T (to the board clock's drift allowance, 1000 ppm), through the stall; arrival
    # stamps would have given 15 readings 10 us apart
    assert max(abs(d - T) for d in steps) < 1e-3
    assert all(s <= arrival for s, (_, arrival) in zip(stamps, rows))
    assert abs(stamps[0] - 0.0) <= latency  # the phase is the least-delayed line's
    assert clock.counts["seq_gaps"] == 0 and clock.counts["board_restarts"] == 0
    assert clock.counts["stamp_reanchors"] == 0


def test_board_clock_counts_gaps_repeats_and_wraps():
    clock = BoardClock(1.0 / T)
    rows = [(k, k * T + 0.001) for k in range(65530, 65536)] + [(k, k * T + 0.001) for k in range(65539, 65545)]
    out = board_run(clock, rows)  # seq wraps at 65536, three lines lost on the way
    stamps = [s for s, _ in out]
    assert stamps[6] - stamps[5] == pytest.approx(4 * T) and out[6][1] == 3
    assert clock.counts["seq_gaps"] == 3
    assert clock.stamp(65544 % 65536, 65544 * T + 0.002) is None  # a repeated line
    assert clock.counts["seq_repeats"] == 1


def test_board_clock_reanchors_on_a_board_restart_and_a_host_clock_step():
    clock = BoardClock(1.0 / T)
    rows = [(1000 + k, k * T + 0.001) for k in range(20)]
    rows += [(k, (20 + k) * T + 0.001) for k in range(20)]  # the board rebooted: seq from 0
    out = board_run(clock, rows)
    stamps = [s for s, _ in out]
    assert clock.counts["board_restarts"] == 1
    assert all(b > a for a, b in zip(stamps, stamps[1:]))
    assert all(s <= (20 + k) * T + 0.001 + 1e-9 for k, s in enumerate(stamps[20:]))
    # the host clock steps 0.3 s ahead (every line now "late"): re-anchored within ~1 s of lines
    step = [(20 + k, (40 + k) * T + 0.3 + 0.001) for k in range(60)]
    out = board_run(clock, step)
    assert clock.counts["stamp_reanchors"] == 1
    assert step[-1][1] - out[-1][0] < 0.01


def test_board_clock_follows_a_board_running_slightly_slow():
    clock = BoardClock(1.0 / T, drift_ppm=1000.0)
    true_T = T * (1 + 500e-6)  # 500 ppm slow
    rows = [(k, k * true_T + 0.002) for k in range(3000)]  # 60 s
    out = board_run(clock, rows)
    lateness = [a - s for (s, _), (_, a) in zip(out, rows)]
    assert max(lateness) < 0.01 and min(lateness) >= -1e-9


def test_serial_driver_over_loop_url():
    import serial

    port = serial.serial_for_url("loop://", timeout=0.05)  # what is written is read back
    drv = SerialEncoderDriver(SerialEncoderConfig(port="loop://", read_timeout_s=0.05), opener=lambda: port)
    try:
        assert drv.connected.wait(WAIT_S)
        int32 = lambda v: (v + 2**31) % 2**32 - 2**31  # noqa: E731 - what a 32-bit board sends
        for k in range(5):
            port.write(format_line(k, int32(2**31 - 2 + k), -k))  # the left counter wraps
        port.write(b"garbage\n")
        assert wait_until(lambda: drv.counters()["readings"] == 5 and drv.counters()["malformed"] == 1, WAIT_S)
        got = drv.poll()
        assert [r.left_ticks for r in got] == [2**31 - 2 + k for k in range(5)]  # unwrapped
        assert [r.right_ticks for r in got] == [0, -1, -2, -3, -4]
        assert drv.counters()["seq_gaps"] == 0
    finally:
        drv.close()


def test_missing_port_is_counted_not_fatal():
    drv = SerialEncoderDriver(SerialEncoderConfig(port="/dev/does-not-exist-copa", reopen_interval_s=0.05,
                                                  read_timeout_s=0.05))
    try:
        assert wait_until(lambda: drv.counters()["port_errors"] >= 1, WAIT_S)
        assert drv.poll() == [] and not drv.connected.is_set()
    finally:
        drv.close()
