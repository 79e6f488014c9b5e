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
MAX_CLOCK_STEP_S = 0.002  # wall minus monotonic moving more than this is a clock step, not drift
MAX_TRIES = 3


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


def _wall_minus_monotonic_s() -> float:
    return time.time() - time.monotonic()


def _send_two_and_poll_late(ep: MavlinkEndpoint, tx: socket.socket):
    """(send wall times, messages, poll wall time, wall-clock step over the exchange, s)."""
    offset0 = _wall_minus_monotonic_s()
    sent = []
    for _ in range(2):
        sent.append(time.time())
        tx.sendto(_heartbeat(), ep.listen_addr)
        time.sleep(SPACING_S)
    time.sleep(POLL_DELAY_S)
    polled = time.time()
    msgs = ep.poll()
    return sent, msgs, polled, abs(_wall_minus_monotonic_s() - offset0)


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="SO_TIMESTAMPNS is Linux's")
def test_messages_carry_their_kernel_arrival_time():
    ep = MavlinkEndpoint(EndpointConfig(listen_host="127.0.0.1", listen_port=0, send_to_port=9))
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        # The kernel stamps with the wall clock, which the host may step (NTP, a VM resuming):
        # an exchange the wall clock stepped through says nothing, so it is made again (bounded).
        for _ in range(MAX_TRIES):
            sent, msgs, polled, step_s = _send_two_and_poll_late(ep, tx)
            if step_s < MAX_CLOCK_STEP_S:
                break
        assert step_s < MAX_CLOCK_STEP_S, f"the wall clock stepped {step_s:.3f} s in every try"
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
