"""ugv_agent.encoders: the serial line protocol, and the serial driver over a real pty pair and
pyserial's loop:// URL (readings timestamped on arrival, malformed lines counted, counters
unwrapped)."""

import os
import time

import pytest

from ugv_agent.encoders import (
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


def test_serial_driver_over_a_pty_stamps_on_arrival_and_counts_bad_lines():
    master, slave, path = open_pty()
    drv = SerialEncoderDriver(SerialEncoderConfig(port=path, baudrate=115200, read_timeout_s=0.05))
    try:
        assert drv.connected.wait(WAIT_S)
        t_before = time.time()
        os.write(master, format_line(0, 100, 200))
        os.write(master, b"$ENC,1,2,3*00\r\n")  # bad checksum: dropped, counted
        os.write(master, b"noise without newline " * 8 + b"\n")  # too long / not protocol
        os.write(master, format_line(2, 110, 190))  # seq 1 lost
        os.write(master, format_line(3, 120, 180)[:10])  # half a line, rest later
        assert wait_until(lambda: drv.counters()["readings"] >= 2, WAIT_S)
        os.write(master, format_line(3, 120, 180)[10:])
        assert wait_until(lambda: drv.counters()["readings"] >= 3, WAIT_S)
        got = drv.poll()
        assert [(r.left_ticks, r.right_ticks) for r in got] == [(100, 200), (110, 190), (120, 180)]
        assert all(t_before <= r.stamp_s <= time.time() for r in got)
        assert got[0].stamp_s <= got[1].stamp_s < got[2].stamp_s
        c = drv.counters()
        assert c["malformed"] == 2 and c["seq_gaps"] == 1
        assert drv.poll() == []
    finally:
        drv.close()
        os.close(master)
        os.close(slave)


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
