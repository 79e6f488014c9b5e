"""The vehicle endpoint stamps each message with its arrival, not with the poll that read it: a
vehicle loop that polls late still measures the setpoint stream as it arrived."""

import socket
import sys
import time

import pytest

from sim.vehicle.config import EndpointConfig
from sim.vehicle.endpoint import MavlinkEndpoint, rx_wall_s
from uav_agent.mavlink._pymavlink import mavlink

POLL_DELAY_S = 0.3  # the endpoint is read this long after the datagrams arrived
SPACING_S = 0.02  # between the two datagrams
WARMUP_DELAY_S = 0.05  # a probe datagram is read this long after it was sent
WARMUP_TIMEOUT_S = 5.0


class _Sink:
    def __init__(self):
        self.buf = b""

    def write(self, b):
        self.buf = bytes(b)


def _heartbeat() -> bytes:
    sink = _Sink()
    mav = mavlink.MAVLink(sink, srcSystem=1, srcComponent=191)
    mav.heartbeat_send(mavlink.MAV_TYPE_ONBOARD_CONTROLLER, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
    return sink.buf


def _send(ep: MavlinkEndpoint, tx: socket.socket) -> float:
    t_sent = time.time()
    tx.sendto(_heartbeat(), ep.listen_addr)
    return t_sent


def _wait_for_kernel_stamps(ep: MavlinkEndpoint, tx: socket.socket) -> bool:
    """True once a probe datagram read WARMUP_DELAY_S after it was sent carries a stamp from
    before that read. Linux enables receive timestamps lazily (a deferred work item after the
    first socket asks); until it runs, the kernel stamps a datagram when it is read (measured in
    CI under load: the stamp of a datagram read 0.3 s late was the read's time). Bounded."""
    end = time.monotonic() + WARMUP_TIMEOUT_S
    while time.monotonic() < end:
        _send(ep, tx)
        time.sleep(WARMUP_DELAY_S)
        polled = time.time()
        msgs = ep.poll()
        if msgs and rx_wall_s(msgs[-1][0]) < polled - WARMUP_DELAY_S / 2:
            return True
    return False


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="SO_TIMESTAMPNS is Linux's")
def test_messages_carry_their_kernel_arrival_time():
    ep = MavlinkEndpoint(EndpointConfig(listen_host="127.0.0.1", listen_port=0, send_to_port=9))
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        assert _wait_for_kernel_stamps(ep, tx), f"no kernel receive stamp within {WARMUP_TIMEOUT_S} s"
        sent = []
        for _ in range(2):
            sent.append(_send(ep, tx))
            time.sleep(SPACING_S)
        time.sleep(POLL_DELAY_S)
        polled = time.time()
        msgs = ep.poll()
        assert [m.get_type() for m, _ in msgs] == ["HEARTBEAT", "HEARTBEAT"]
        stamps = [rx_wall_s(m) for m, _ in msgs]
        for t_sent, t_rx in zip(sent, stamps):
            assert t_sent - 0.005 <= t_rx < polled - POLL_DELAY_S / 2  # arrival, not the poll
        assert stamps[1] - stamps[0] == pytest.approx(SPACING_S, abs=0.015)
    finally:
        tx.close()
        ep.sock.close()


def test_a_message_from_elsewhere_has_no_arrival_time():
    assert rx_wall_s(mavlink.MAVLink_heartbeat_message(0, 0, 0, 0, 0, 3)) is None
