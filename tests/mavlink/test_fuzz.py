"""Garbage and implausible values on both ends never raise: they are refused and counted, and the
state stays finite (hypothesis; a few hundred examples here, more with HYPOTHESIS_PROFILE)."""

import math
import socket
import time

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from common.config import load_vehicle
from sim.config import load_sim_config
from sim.scenario import initial_state, load_scenario
from sim.vehicle.config import Px4ParamsConfig, VehicleSimConfig
from sim.vehicle.endpoint import MavlinkEndpoint
from sim.vehicle.vehicle import SimVehicle
from uav_agent.mavlink import MavlinkLinkConfig, make_link
from uav_agent.mavlink._pymavlink import mavlink

FUZZ = settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
floats = st.one_of(st.floats(width=32, allow_nan=True, allow_infinity=True), st.sampled_from([0.0, 1.0, -1.0]))
COMMANDS = [400, 176, 22, 21, 20, 511, 512, 520, 1000, 1001, 187, 12345]


@pytest.fixture(scope="module")
def vehicle():
    cfg = VehicleSimConfig.model_validate({"start": "air", "endpoint": {"listen_port": 0, "send_to_port": 9}})
    ep = MavlinkEndpoint(cfg.endpoint)
    v = SimVehicle(load_vehicle(), load_sim_config(), cfg, initial_state(load_scenario("scenarios/circle_demo.yaml"),
                                                                          load_vehicle()), ep)
    yield v
    ep.close()


def wire(v, msg):
    """The message as the vehicle would receive it (packed and parsed: float32 fields)."""
    parser = mavlink.MAVLink(None, 255, 190)
    parser.robust_parsing = True
    out = parser.parse_buffer(msg.pack(mavlink.MAVLink(None, 255, 190))) or []
    return [m for m in out if m.get_type() != "BAD_DATA"]


message = st.one_of(
    st.builds(lambda mask, q, r, p, y, t: ("att", mask, q, r, p, y, t), st.integers(0, 255),
              st.lists(floats, min_size=4, max_size=4), floats, floats, floats, floats),
    st.builds(lambda c, ps: ("cmd", c, ps), st.sampled_from(COMMANDS), st.lists(floats, min_size=7, max_size=7)),
    st.builds(lambda n, x, t: ("param", n, x, t), st.sampled_from(["COM_OF_LOSS_T", "COM_OBL_RC_ACT", "MPC_THR_HOVER",
                                                                   "NOPE"]), floats, st.sampled_from([6, 9, 42])),
    st.builds(lambda p, r: ("gimbal", p, r), floats, floats),
    st.builds(lambda mask, xs: ("pos", mask, xs), st.integers(0, 4095), st.lists(floats, min_size=8, max_size=8)),
)


def build(v, spec):
    m = v.mav
    kind = spec[0]
    if kind == "att":
        _, mask, q, r, p, y, t = spec
        return m.set_attitude_target_encode(0, 1, 1, mask, q, r, p, y, t)
    if kind == "cmd":
        return m.command_long_encode(1, 1, spec[1], 0, *spec[2])
    if kind == "param":
        return m.param_set_encode(1, 1, spec[1].encode(), spec[2], spec[3])
    if kind == "gimbal":
        return m.gimbal_manager_set_pitchyaw_encode(1, 1, 0, 0, spec[1], math.nan, spec[2], math.nan)
    _, mask, xs = spec
    return m.set_position_target_local_ned_encode(0, 1, 1, 1, mask, *xs[:6], 0, 0, 0, xs[6], xs[7])


@FUZZ
@given(st.lists(message, min_size=1, max_size=6))
def test_vehicle_survives_implausible_messages(vehicle, specs):
    for spec in specs:
        for msg in wire(vehicle, build(vehicle, spec)):
            vehicle.handle(msg)
    for _ in range(3):
        vehicle.step(0.01)
    s = vehicle.plant.state
    assert s.is_finite() and math.isfinite(vehicle.gimbal.angle_rad)
    assert all(math.isfinite(float(x)) for x in vehicle.params.values.values())
    Px4ParamsConfig.model_validate({k: x for k, x in vehicle.params.values.items() if k != "MPC_THR_HOVER"})
    assert 0.1 <= vehicle.params("MPC_THR_HOVER") <= 0.8


@FUZZ
@given(st.lists(st.binary(min_size=0, max_size=300), min_size=1, max_size=5))
def test_garbage_datagrams_never_raise(vehicle, datagrams):
    ep = vehicle.endpoint
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        for d in datagrams:
            s.sendto(b"\xfd" + d if d[:1] == b"x" else d, ep.listen_addr)
    time.sleep(0.001)
    for msg, addr in ep.poll():
        vehicle.handle(msg, addr)


@FUZZ
@given(st.lists(st.tuples(st.sampled_from(["aq", "lp", "gim", "imu"]), st.lists(floats, min_size=7, max_size=7)),
                min_size=1, max_size=5))
def test_link_refuses_implausible_telemetry(link_with_sender, items):
    link, tx = link_with_sender
    for kind, x in items:
        if kind == "aq":
            tx.mav.attitude_quaternion_send(0, *x[:4], *x[4:7])
        elif kind == "lp":
            tx.mav.local_position_ned_send(0, *x[:6])
        elif kind == "gim":
            tx.mav.gimbal_device_attitude_status_send(0, 0, 0, 32, x[:4], x[4], x[5], x[6], 0, 0.0, math.nan, 1)
        else:
            tx.mav.highres_imu_send(0, *x[:6], 0, 0, 0, 1000.0, 0.0, 0.0, 20.0, 0x3F)
    time.sleep(0.005)
    for get in (link.attitude, link.local_position, link.imu, link.gimbal_device):
        v = get()
        if v is None:
            continue
        for field in ("q_W_B", "omega_B", "p_B_in_W", "v_B_in_W", "accel_B_m_s2", "gyro_B_rad_s", "gimbal_angle"):
            if hasattr(v, field):
                assert np.all(np.isfinite(getattr(v, field)))
    assert link._thread.is_alive()


@pytest.fixture(scope="module")
def link_with_sender():
    from uav_agent.mavlink._pymavlink import mavutil

    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    link = make_link(MavlinkLinkConfig(connection=f"udpin:127.0.0.1:{port}", message_rates_hz={}))
    tx = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=1, source_component=1)
    tx.mav.heartbeat_send(mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_PX4, 0, 0, 3)
    link.wait_heartbeat(2.0)
    yield link, tx
    counts = link.counters()
    link.close()
    tx.close()
    assert counts["implausible"] > 0  # the non-finite / non-unit values were refused, and counted


def test_no_handler_raised(vehicle):
    """Runs after the fuzzing above (same module vehicle): refusals are explicit, not exceptions."""
    assert vehicle.counters()["malformed"] == 0, vehicle.counters()
