"""The loggers' own logic: the UGV forecast path, Psi, body pitch, bad input, the UGV agent wired
to telemetry (in process on the in-memory transport, and ``copa ugv --rrd`` as a process)."""

from __future__ import annotations

import math
import subprocess
import sys

import numpy as np
import pytest

from common.config import CameraConfig, GimbalConfig, UGVConfig
from common.rotations import quat_from_axis_angle, quat_from_yaw, quat_mul
from common.telemetry import Telemetry, TelemetryConfig, free_port
from uav_agent.telemetry import UAVTelemetry, body_pitch_rad, split_target_motion, ugv_forecast_path
from ugv_agent.telemetry import UGVTelemetry


# -- pure functions ----------------------------------------------------------------------------


def test_forecast_path_straight_and_accelerating():
    p = ugv_forecast_path(2.0, np.zeros(10), np.zeros(10), 0.1)
    assert p.shape == (11, 3)
    np.testing.assert_allclose(p[:, 0], 2.0 * 0.1 * np.arange(11))
    np.testing.assert_allclose(p[:, 1:], 0.0)
    q = ugv_forecast_path(1.0, np.full(20, 0.5), np.zeros(20), 0.1)
    t = 2.0
    assert q[-1, 0] == pytest.approx(1.0 * t + 0.5 * 0.5 * t * t)  # exact with the mid-point speed


def test_forecast_path_turns_on_a_circle():
    v, w = 1.5, 0.5
    p = ugv_forecast_path(v, np.zeros(40), np.full(40, w), 0.05)
    r = v / w
    centre = np.array([0.0, r])  # a left turn (omega_z > 0, z up) curves toward +y
    dist = np.linalg.norm(p[:, :2] - centre, axis=1)
    np.testing.assert_allclose(dist, r, rtol=1e-3)
    assert p[-1, 1] > 0.0


def test_forecast_path_rejects_mismatched_lengths():
    with pytest.raises(ValueError):
        ugv_forecast_path(1.0, np.zeros(3), np.zeros(4), 0.1)


def test_split_target_motion_takes_a_x_and_omega_z():
    psi = np.zeros((5, 6))
    psi[:, 0] = np.arange(5)
    psi[:, 1] = 9.0  # v_x omega_z: not a_x
    psi[:, 5] = -np.arange(5)
    a, w = split_target_motion(psi)
    np.testing.assert_array_equal(a, np.arange(5))
    np.testing.assert_array_equal(w, -np.arange(5))
    with pytest.raises(ValueError):
        split_target_motion(np.zeros((5, 3)))


def test_body_pitch_is_nose_down_positive_and_ignores_yaw():
    q = quat_mul(quat_from_yaw(1.2), quat_from_axis_angle(np.array([0.0, 1.0, 0.0]), 0.2))
    assert body_pitch_rad(q) == pytest.approx(0.2)
    # nose down: the body x axis has a negative z component in N
    assert body_pitch_rad(quat_from_axis_angle(np.array([0.0, 1.0, 0.0]), -0.3)) == pytest.approx(-0.3)


# -- bad input is counted, never raised (a control loop must not die of telemetry) ----------------


def test_bad_arguments_are_rejected_and_counted(tmp_path, clean_env):
    tele = Telemetry(TelemetryConfig(rrd=str(tmp_path / "b.rrd"), send_blueprint=False))
    uav = UAVTelemetry(tele, CameraConfig(), GimbalConfig())
    try:
        uav.camera(0.0, np.zeros((10, 10), np.float32))  # not uint8
        uav.camera(0.1, np.zeros((480, 640), np.uint8), {1: np.zeros((3, 2))})  # a 3-corner tag
        uav.estimate(0.0, np.zeros(12))
        x = np.zeros(13)
        uav.estimate(0.0, x)  # zero quaternion
        x[6], x[0] = 1.0, math.nan
        uav.estimate(0.1, x)
        uav.plan(0.0, np.zeros((1, 13)))
        uav.reference(0.0, np.full((5, 3), math.inf))
        uav.target_motion(0.0, 1.0, 0.0, 0.0, np.zeros(3), np.zeros(4), 0.1)
        uav.target_motion(0.0, 1.0, 0.0, 0.0, np.zeros(3), np.zeros(3), 0.0)
        uav.estimator_std(0.0, np.zeros(2), np.zeros(3))
        assert tele.stats().rejected == 10
    finally:
        tele.close()


def test_mode_is_logged_on_changes_only(tmp_path, read_rrd, clean_env):
    tele = Telemetry(TelemetryConfig(rrd=str(tmp_path / "m.rrd"), send_blueprint=False), strict=True)
    uav = UAVTelemetry(tele, CameraConfig(), GimbalConfig())
    for k, mode in enumerate(["nominal"] * 5 + ["degraded"] * 3 + ["failsafe"] * 4):
        uav.mode(k * 0.02, mode)
    uav.mpc(0.0, 1.0, 5, "solved", "ok")
    uav.mpc(0.02, 1.0, 5, "solved", "ok")
    uav.mpc(0.04, 1.0, 50, "maximum iterations reached", "fallback_shift")
    tele.close()
    rrd = read_rrd(tmp_path / "m.rrd")
    assert [v[0] for v in rrd.column("uav/mode", "StateChange:state")[1]] == ["nominal", "degraded", "failsafe"]
    texts = [v[0] for v in rrd.column("uav/log", "TextLog:text")[1]]
    assert texts == ["mode nominal", "MPC: status fallback_shift, OSQP maximum iterations reached",
                     "mode nominal -> degraded", "mode degraded -> failsafe"]  # in time order
    assert [v[0] for v in rrd.column("uav/mpc_status", "StateChange:state")[1]] == ["ok", "fallback_shift"]  # on change


# -- the UGV agent --------------------------------------------------------------------------------


def test_ugv_wheel_speeds_from_ticks(tmp_path, read_rrd, clean_env):
    ugv_cfg = UGVConfig()
    tele = Telemetry(TelemetryConfig(rrd=str(tmp_path / "w.rrd"), send_blueprint=False), strict=True)
    ugv = UGVTelemetry(tele, "ugv7", ugv_cfg)
    per_m = ugv_cfg.encoder_ticks_per_rev / (2 * math.pi * ugv_cfg.wheel_radius_m)
    for k in range(51):  # 1 s at 50 Hz: left 1 m/s, right 2 m/s
        ugv.reading(k * 0.02, round(k * 0.02 * 1.0 * per_m), round(k * 0.02 * 2.0 * per_m))
        ugv.estimate(k * 0.02, 1.5, 0.0, 2.0, valid=k > 10)
    tele.close()
    rrd = read_rrd(tmp_path / "w.rrd")
    left = np.array([v[0] for v in rrd.column("ugv/ugv7/wheels/left_m_s", "Scalars:scalars")[1]])
    right = np.array([v[0] for v in rrd.column("ugv/ugv7/wheels/right_m_s", "Scalars:scalars")[1]])
    assert left.size == right.size == 50
    np.testing.assert_allclose(left, 1.0, atol=1.0 / per_m / 0.02)  # one tick of quantization
    np.testing.assert_allclose(right, 2.0, atol=1.0 / per_m / 0.02)
    assert rrd.rows["ugv/ugv7/encoders/left_ticks"] == 11  # health rate: 10 Hz over 1 s
    assert rrd.rows["ugv/ugv7/estimate/v_x_m_s"] == 40  # invalid values are not plotted ...
    assert rrd.rows["ugv/ugv7/estimate/valid"] == 51  # ... their flag is


def test_ugv_agent_in_process_logs_encoders_and_estimates(tmp_path, read_rrd, clean_env):
    from common.config import load_vehicle
    from common.topics import topic
    from common.transport import InMemoryBus, InMemoryTransport
    from sim.config import load_sim_config
    from sim.scenario import load_scenario
    from sim.ugv_node import SimUGVNode
    from ugv_agent.config import load_agent_config
    from ugv_agent.encoders import SimEncoderDriver
    from ugv_agent.node import UGVAgent

    wall = [1.7e9]
    clock = lambda: wall[0]  # noqa: E731
    bus = InMemoryBus()
    sim_side, agent_side, probe = (InMemoryTransport(bus, fleet="f", wall_clock=clock) for _ in range(3))
    cfg = load_agent_config("ugv.yaml")
    tele = Telemetry(TelemetryConfig(rrd=str(tmp_path / "a.rrd"), send_blueprint=False), strict=True)
    sim = SimUGVNode(load_scenario("scenarios/random.yaml"), load_vehicle(), load_sim_config(), sim_side, "ugv1", clock)
    agent = UGVAgent(cfg, cfg.ugv(), agent_side, SimEncoderDriver(agent_side, "ugv1"), clock,
                     telemetry=UGVTelemetry(tele, "ugv1", cfg.ugv()))
    motion = probe.subscribe(topic("ugv_motion"), "ugv1", queue_size=10_000)
    try:
        for _ in range(150):  # 3 s
            sim.step()
            wall[0] += 0.02
            agent.step()
    finally:
        tele.close()
        for t in (sim_side, agent_side, probe):
            t.close()
    msgs = motion.drain()
    rrd = read_rrd(tmp_path / "a.rrd")
    assert rrd.rows["ugv/ugv1/estimate/valid"] == len({m.stamp_s for m in msgs})  # one row per distinct estimate
    logged = [v[0] for v in rrd.column("ugv/ugv1/estimate/v_x_m_s", "Scalars:scalars")[1]]
    published = [m.v_x for m in msgs if m.v_x_valid]
    assert len(logged) > 100
    np.testing.assert_allclose(sorted(logged), sorted({m.stamp_s: m.v_x for m in msgs if m.v_x_valid}.values()),
                               rtol=1e-6)
    assert published
    assert rrd.rows["ugv/ugv1/wheels/left_m_s"] > 100


def test_copa_ugv_cli_writes_an_rrd_and_exits_0(tmp_path, subprocess_env, read_rrd):
    from sim.loopback import make_test_pki

    rrd = tmp_path / "ugv.rrd"
    pki = make_test_pki(tmp_path / "pki", "default")  # the agent runs with TLS + access control, as shipped
    cmd = [sys.executable, "-m", "experiments.cli", "ugv", "--duration", "1.5", "--rrd", str(rrd), "--pki", str(pki),
           "--listen", f"tls/127.0.0.1:{free_port()}", "--connect", f"tls/127.0.0.1:{free_port()}",
           "--rerun-recording-id", "cli-test"]
    done = subprocess.run(cmd, env=subprocess_env(), capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr[-2000:]
    contents = read_rrd(rrd)
    assert [r.recording_id for r in contents.recordings] == ["cli-test"]
    # no simulator: no encoder readings, the estimate is published invalid (its flag is logged)
    assert contents.rows["ugv/ugv1/estimate/valid"] >= 1
    bad = subprocess.run([sys.executable, "-m", "experiments.cli", "ugv", "--rrd", str(tmp_path / "no" / "x.rrd")],
                         env=subprocess_env(), capture_output=True, text=True, timeout=60)
    assert bad.returncode == 2 and "--rrd" in bad.stderr and "Traceback" not in bad.stderr
