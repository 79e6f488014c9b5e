"""The link against the simulated vehicle: real classes, real MAVLink over UDP on 127.0.0.1."""

import math
import threading
import time

import numpy as np
import pytest

from common.rotations import quat_to_rot
from common.topics import topic
from common.transport import InMemoryBus, InMemoryTransport
from uav_agent.mavlink import LinkError, MavlinkLinkConfig, make_link, px4
from uav_agent.mavlink._pymavlink import mavlink, mavutil
from uav_agent.mavlink.px4 import MavResult
from uav_agent.mavlink.signing import create_key_file

pytestmark = pytest.mark.integration

REST_TICK_SPREAD = 3  # ticks from the median: |jitter| <= 2 unless a 5-sigma draw


def angle_between(q1, q2) -> float:
    R = quat_to_rot(q1).T @ quat_to_rot(q2)
    return math.degrees(math.acos(max(-1.0, min(1.0, (np.trace(R) - 1) / 2))))


def test_heartbeat_params_version_and_telemetry_match_truth(mh, vehicle_cfg):
    with mh.sim_vehicle(start="air") as (node, port), mh.link_to(port) as link:
        hb = link.wait_heartbeat(5.0)
        assert hb.autopilot == mavlink.MAV_AUTOPILOT_PX4 and hb.armed and hb.mode == px4.AUTO_LOITER
        vp = link.read_vehicle_params()
        assert vp.hover_thrust == pytest.approx(1.0 / vehicle_cfg.quadrotor.thrust_to_weight, abs=1e-6)
        assert vp.hover_thrust == pytest.approx(node.vehicle.hover_thrust, abs=1e-6)
        assert (vp.offboard_loss_timeout_s, vp.offboard_loss_action) == (pytest.approx(1.0), 4)
        assert isinstance(vp.offboard_loss_action, int)  # INT32 decoded bytewise, as PX4 sends it
        v = link.request_autopilot_version()
        assert v.capabilities & mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE
        assert v.flight_sw_version_str == "1.15.0"
        assert mh.wait_until(lambda: link.health().rates_hz.get("GIMBAL_DEVICE_ATTITUDE_STATUS", 0) > 20, 3.0), \
            "the link's SET_MESSAGE_INTERVAL should raise the gimbal status from PX4's 1 Hz"
        time.sleep(0.3)
        truth = node.vehicle.plant.state
        att, pos, gim = link.attitude(), link.local_position(), link.gimbal_device()
        assert angle_between(att.q_W_B, truth.q_W_B) < 1.0
        assert np.linalg.norm(pos.p_B_in_W - truth.p_B_in_W) < 0.05
        assert np.linalg.norm(pos.v_B_in_W - truth.v_B_in_W) < 0.1
        assert gim.gimbal_angle == pytest.approx(node.vehicle.gimbal.angle_rad, abs=0.01)
        assert link.landed_state().name == "IN_AIR"
        assert 14.0 < link.battery().voltage_v <= 16.8
        h = mh.wait_until(lambda: (lambda h: h if h.heartbeat_rate_hz > 0 else None)(link.health()), 2.5)
        assert h.alive and 0.5 < h.heartbeat_rate_hz < 1.5
        assert h.rates_hz["ATTITUDE_QUATERNION"] > 80 and h.rates_hz["LOCAL_POSITION_NED"] > 15
        # the link's default requests stop what the agent does not read (interval -1), as PX4 would
        for name in ("ATTITUDE", "HIGHRES_IMU", "GLOBAL_POSITION_INT"):
            assert node.vehicle.streams[name].period_s == math.inf, name
        assert link.attitude().source == "ATTITUDE_QUATERNION"  # at 100 Hz ATTITUDE would often be newer
        c = link.counters()
        assert c["messages"] > 100 and c["bad_crc"] == c["unknown_sysid"] == c["implausible"] == 0


def _stream(link, stop: threading.Event, T, w, period_s=0.01):
    while not stop.is_set():
        link.send_rates_thrust(T(), w())
        time.sleep(period_s)


def test_offboard_needs_a_stream_and_is_left_when_it_stops(mh):
    with mh.sim_vehicle(start="air", params={"COM_FAIL_ACT_T": 0.5}) as (node, port), mh.link_to(port) as link:
        link.wait_heartbeat(5.0)
        link.read_vehicle_params()
        assert link.set_param("COM_OF_LOSS_T", 0.3) == pytest.approx(0.3)
        assert node.vehicle.params("COM_OF_LOSS_T") == pytest.approx(0.3)
        r = link.set_mode("OFFBOARD")
        assert r.result == MavResult.TEMPORARILY_REJECTED and not r
        assert node.vehicle.mode == px4.AUTO_LOITER

        cmd = {"T": 9.81, "w": np.zeros(3)}
        stop = threading.Event()
        th = threading.Thread(target=_stream, args=(link, stop, lambda: cmd["T"], lambda: cmd["w"]), daemon=True)
        th.start()
        try:
            time.sleep(0.3)
            assert link.set_mode("OFFBOARD").accepted
            assert link.wait_mode("OFFBOARD", 2.5)
            # a rate setpoint reaches the plant unchanged: FLU -> FRD -> FLU, T -> thrust -> T
            cmd["T"], cmd["w"] = 10.5, np.array([0.05, -0.1, 0.15])
            sp = mh.wait_until(lambda: node.vehicle.offboard_sp if node.vehicle.offboard_sp[1] > 10 else None, 1.0)
            assert sp[0] == "rates" and sp[1] == pytest.approx(10.5, rel=1e-5)
            assert np.allclose(sp[2], [0.05, -0.1, 0.15], atol=1e-6)
            cmd["T"], cmd["w"] = 9.81, np.zeros(3)
            time.sleep(0.2)
        finally:
            stop.set()
            th.join(timeout=2.0)
        t_stop = time.monotonic()
        assert link.wait_mode("AUTO.LOITER", 2.5), "the vehicle must leave OFFBOARD (hold) when the stream stops"
        assert node.vehicle.commander.failsafe is not None
        assert link.wait_mode("AUTO.LAND", 2.5), "then land after COM_FAIL_ACT_T"
        assert time.monotonic() - t_stop >= 0.3 + 0.5
        assert link.setpoint_stats()["max_gap_s"] < 0.1


def test_gimbal_v2_angle_rate_and_servo_through_actuator(mh):
    with mh.sim_vehicle(start="air") as (node, port):
        with mh.link_to(port) as link:
            link.wait_heartbeat(5.0)
            assert link.command(mavlink.MAV_CMD_DO_GIMBAL_MANAGER_CONFIGURE,
                                (1, 191, -1, -1, 0, 0, 0)).accepted
            assert link.gimbal.set_angle(0.5)
            assert mh.wait_until(lambda: abs(node.vehicle.gimbal.angle_rad - 0.5) < 0.01, 2.0)
            fb = mh.wait_until(lambda: (lambda f: f if f and abs(f.gimbal_angle - 0.5) < 0.01 else None)(
                link.gimbal.feedback()), 2.0)
            assert fb.source == "device"
            a0 = node.vehicle.gimbal.angle_rad
            t0 = time.monotonic()
            assert link.gimbal.set_rate(-0.4)
            time.sleep(0.5)
            link.gimbal.set_rate(0.0)
            dt = time.monotonic() - t0
            assert node.vehicle.gimbal.angle_rad - a0 == pytest.approx(-0.4 * dt, abs=0.06)
            assert not link.gimbal.set_angle(math.nan) and link.gimbal.counters()["rejected"] == 1
        servo = {"kind": "servo", "angle_min_deg": -83.0, "angle_max_deg": 83.0}
        with mh.link_to(port, gimbal=servo) as link:
            link.wait_heartbeat(5.0)
            assert link.gimbal.set_angle(-0.4)
            assert mh.wait_until(lambda: abs(node.vehicle.gimbal.angle_rad + 0.4) < 0.01, 2.0)
            assert link.gimbal.feedback().gimbal_angle == pytest.approx(-0.4)
            assert link.gimbal.feedback().source == "commanded"


def test_signing_end_to_end(mh, tmp_path):
    key = tmp_path / "fc.key"
    create_key_file(key)
    with mh.sim_vehicle(start="air", endpoint={"signing_key_file": str(key)}) as (node, port):
        with mh.link_to(port, signing={"key_file": str(key)}) as link:
            link.wait_heartbeat(5.0)
            assert link.read_param("COM_OF_LOSS_T") == pytest.approx(1.0)
            assert link.set_mode("POSCTL").accepted
            assert link.counters()["signed_ok"] > 10 and link.counters()["unsigned"] == 0
            assert node.endpoint.counters()["signed_ok"] >= 2
            # an unsigned sender on the vehicle's port: its command is dropped and counted
            rogue = mavutil.mavlink_connection(f"udpout:127.0.0.1:{node.endpoint.listen_addr[1]}", source_system=255)
            rogue.mav.command_long_send(1, 1, mavlink.MAV_CMD_NAV_LAND, 0, 0, 0, 0, 0, 0, 0, 0)
            assert mh.wait_until(lambda: node.endpoint.counters()["unsigned"] >= 1, 2.0)
            rogue.close()
            assert node.vehicle.mode == px4.POSCTL
        assert (tmp_path / "fc.key.timestamp").exists() and (tmp_path / "fc.key.vehicle.timestamp").exists()
        # the link without the key: the vehicle drops its commands (no ack)
        with mh.link_to(port) as link:
            link.wait_heartbeat(5.0)
            r = link.command(mavlink.MAV_CMD_NAV_LAND, timeout_s=0.3, retries=1)
            assert r.result is None and r.attempts == 2
            assert node.vehicle.mode == px4.POSCTL
    # a signed link and an unsigned vehicle: no heartbeat gets through
    with mh.sim_vehicle() as (node, port), mh.link_to(port, signing={"key_file": str(key)}) as link:
        with pytest.raises(LinkError, match="no heartbeat"):
            link.wait_heartbeat(1.0)
        assert link.counters()["unsigned"] > 0


def test_bad_connection_strings_and_a_silent_vehicle(mh):
    with pytest.raises(LinkError, match="cannot open serial:/dev/ttyCOPA_NONE"):
        make_link(MavlinkLinkConfig(connection="serial:/dev/ttyCOPA_NONE:921600"))
    with pytest.raises(LinkError, match="cannot open udpin:192.0.2.1"):
        make_link(MavlinkLinkConfig(connection="udpin:192.0.2.1:14540", allow_non_loopback=True))
    for bad in ("bogus", "udpin:127.0.0.1", "udpin:127.0.0.1:99999", "tcp:localhost:x"):
        with pytest.raises(ValueError):
            MavlinkLinkConfig(connection=bad)
    with pytest.raises(ValueError, match="non-loopback"):
        MavlinkLinkConfig(connection="udpin:0.0.0.0:14540")
    port = mh.free_udp_port()
    with mh.link_to(port) as link:
        # a ground station's heartbeat is not an autopilot's
        gcs = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=255)
        gcs.mav.heartbeat_send(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
        t0 = time.monotonic()
        with pytest.raises(LinkError, match=f"no heartbeat from a flight controller on udpin:127.0.0.1:{port}"):
            link.wait_heartbeat(0.5)
        assert 0.45 < time.monotonic() - t0 < 1.5
        gcs.close()
        with pytest.raises(LinkError, match="wait_heartbeat first"):
            link.arm()
        with pytest.raises(LinkError, match="hover thrust"):
            link.send_rates_thrust(9.81, np.zeros(3))


def test_link_lost_after_the_timeout_and_close_is_prompt(mh):
    with mh.sim_vehicle() as (node, port):
        link = make_link(MavlinkLinkConfig(connection=f"udpin:127.0.0.1:{port}", link_timeout_s=0.5))
        link.wait_heartbeat(5.0)
        assert link.health().alive
    # the vehicle is gone
    assert mh.wait_until(lambda: not link.health().alive, 1.5)
    assert link.health().heartbeat_age_s >= 0.5
    t0 = time.monotonic()
    link.close()
    assert time.monotonic() - t0 < 0.5


@pytest.mark.realtime  # counts messages in wall-clock windows
def test_ugv_is_published_and_the_frame_hook_runs(mh):
    bus = InMemoryBus()
    pub_side, sub_side = InMemoryTransport(bus, fleet="t"), InMemoryTransport(bus, fleet="t")
    sub = sub_side.subscribe(topic("ugv_encoders"), "ugv1", queue_size=256)
    truth = sub_side.subscribe(topic("sim_ugv_truth"), "ugv1", queue_size=256)
    worlds = []
    with mh.sim_vehicle(transport=pub_side) as (node, port):
        node.frame_sinks.append(worlds.append)
        node.frame_sinks.append(lambda w: 1 / 0)  # a broken sink is counted, not fatal
        time.sleep(1.0)
        ticks, truths = sub.drain(), truth.drain()
        # 50 Hz over ~1 s of wall time, plus what the vehicle published while starting
        assert 35 <= len(ticks) <= 80 and len(truths) == pytest.approx(len(ticks), abs=2)
        assert 20 <= len(worlds) <= 40
        w = worlds[-1]
        assert w.ugv is not None and w.p_B_in_W.shape == (3,) and w.mode == "POSCTL"
        assert node.sink_errors == len(worlds)


@pytest.mark.realtime  # tick jitter of a vehicle loop that must keep real time
def test_ugv_waits_for_offboard_when_asked(mh):
    bus = InMemoryBus()
    sub = InMemoryTransport(bus, fleet="t").subscribe(topic("ugv_encoders"), "ugv1", queue_size=256)
    with mh.sim_vehicle(transport=InMemoryTransport(bus, fleet="t"), start="air", ugv_start="offboard") as (node, port):
        with mh.link_to(port) as link:
            link.wait_heartbeat(5.0)
            link.set_hover_thrust(0.4)
            time.sleep(0.3)
            # the encoders publish from the start, but the UGV waits at rest (tick jitter only)
            before = sub.drain()
            assert len(before) > 5 and not node.ugv_started and node.ugv.release_t_s is None
            for side in ("left_ticks", "right_ticks"):
                ticks = np.array([getattr(m, side) for m in before])
                # at rest only the per-read jitter (sim.yaml: 0.5 tick sigma, not accumulating)
                # moves a count; 0.3 s of the scenario's motion would be hundreds of ticks
                assert np.abs(ticks - np.median(ticks)).max() <= REST_TICK_SPREAD, side
            for _ in range(20):
                link.send_rates_thrust(9.81, np.zeros(3))
                time.sleep(0.01)
            assert link.set_mode("OFFBOARD").accepted
            for _ in range(300):  # bounded: the vehicle's loop reacts within a few periods
                link.send_rates_thrust(9.81, np.zeros(3))
                time.sleep(0.01)
                if node.ugv_started:
                    break
            time.sleep(0.2)
            after = sub.drain()
            assert node.ugv_started and len(after) > 5
            # released: the scenario's command schedule starts now (t = 0 at the release)
            assert node.ugv.release_t_s == pytest.approx(node.ugv.t_sim_s, abs=1.0)
