import math

import numpy as np
import pytest

from common.config import UGVConfig
from sim.config import EncoderNoiseConfig
from sim.ugv import UGVPlant, WheelEncoders, wheel_speeds, yaw_rate_limit

DT = 0.01


def run(plant, seconds, dt=DT):
    states = []
    for _ in range(int(round(seconds / dt))):
        states.append(plant.step(dt).copy())
    return states


def test_speed_is_first_order_when_acceleration_limit_is_not_active():
    cfg = UGVConfig()
    p = UGVPlant(cfg)
    p.set_command(0.5, 0.0)  # 0.5 / 0.3 s = 1.7 m/s^2 < 3 m/s^2 at the start
    states = run(p, 2.0)
    tau = cfg.speed_time_constant_s
    for s in states[::20]:
        assert s.v_x == pytest.approx(0.5 * (1 - math.exp(-s.t_s / tau)), abs=1e-9)


def test_yaw_rate_is_first_order():
    cfg = UGVConfig()
    p = UGVPlant(cfg)
    p.set_command(0.0, 0.8)
    states = run(p, 1.0)
    tau = cfg.yaw_rate_time_constant_s
    for s in states[::10]:
        assert s.omega_z == pytest.approx(0.8 * (1 - math.exp(-s.t_s / tau)), abs=1e-9)
    # the heading integrates the yaw rate
    yaw = 0.8 * (1.0 - tau * (1 - math.exp(-1.0 / tau)))
    assert states[-1].yaw_rad == pytest.approx(yaw, abs=2e-3)


def test_envelope_speed_accel_yaw_rate_and_lateral_accel():
    cfg = UGVConfig()
    p = UGVPlant(cfg)
    p.set_command(50.0, 5.0)
    states = run(p, 12.0)
    v = np.array([s.v_x for s in states])
    a = np.array([s.a_x for s in states])
    w = np.array([s.omega_z for s in states])
    assert v.max() <= cfg.speed_max_m_s + 1e-9 and v.max() > 0.99 * cfg.speed_max_m_s
    assert np.abs(a).max() <= cfg.accel_max_m_s2 + 1e-9
    assert np.isclose(np.abs(a).max(), cfg.accel_max_m_s2)  # the limit is reached
    assert np.abs(w).max() <= cfg.yaw_rate_max_rad_s + 1e-9
    assert np.all(np.abs(v * w) <= cfg.accel_max_m_s2 + 1e-9)
    # at top speed the yaw rate is grip-limited: 3 / 10 = 0.3 rad/s
    assert w[-1] == pytest.approx(cfg.accel_max_m_s2 / cfg.speed_max_m_s, rel=1e-6)
    assert yaw_rate_limit(cfg, 2.0) == cfg.yaw_rate_max_rad_s
    # a_x is dv/dt of each step
    assert np.allclose(np.diff(v), a[1:] * DT)


def test_pose_follows_an_arc():
    cfg = UGVConfig()
    p = UGVPlant(cfg, p0_in_W=(1.0, 2.0), yaw0_rad=0.5, v0_m_s=2.0, omega0_rad_s=0.25)
    p.set_command(2.0, 0.25)
    s = run(p, 4.0)[-1]
    R = 2.0 / 0.25
    c = np.array([1.0, 2.0]) + R * np.array([-math.sin(0.5), math.cos(0.5)])
    assert np.linalg.norm(s.p_N_in_W[:2] - c) == pytest.approx(R, abs=1e-6)
    assert s.yaw_rad == pytest.approx(0.5 + 1.0, abs=1e-9)
    assert s.p_N_in_W[2] == 0.0


def test_bad_inputs():
    p = UGVPlant(UGVConfig())
    with pytest.raises(ValueError):
        p.set_command(float("nan"), 0.0)
    with pytest.raises(ValueError):
        p.step(0.0)


@pytest.mark.parametrize("noise", [EncoderNoiseConfig(tick_jitter_sigma=0.0, slip_sigma=0.0), EncoderNoiseConfig()])
def test_encoders_reproduce_speed_and_yaw_rate_within_quantization(noise):
    cfg = UGVConfig()
    plant = UGVPlant(cfg, v0_m_s=1.5, omega0_rad_s=0.4)
    plant.set_command(1.5, 0.4)
    enc = WheelEncoders(cfg, noise, np.random.default_rng(0))
    period = 0.02  # 50 Hz reads
    prev = enc.read(plant.state, 0.0)
    rad_per_tick = 2 * math.pi / cfg.encoder_ticks_per_rev
    errs_v, errs_w = [], []
    for _ in range(100):
        plant.step(0.01)
        plant.step(0.01)
        r = enc.read(plant.state, period)
        v_l = (r.left_ticks - prev.left_ticks) * rad_per_tick * cfg.wheel_radius_m / period
        v_r = (r.right_ticks - prev.right_ticks) * rad_per_tick * cfg.wheel_radius_m / period
        errs_v.append(0.5 * (v_l + v_r) - plant.state.v_x)
        errs_w.append((v_r - v_l) / cfg.track_width_m - plant.state.omega_z)
        prev = r
    # one tick per read on each wheel, plus the jitter of two reads and slip
    q_v = rad_per_tick * cfg.wheel_radius_m / period  # m/s per tick
    tol_ticks = 1.0 + 2 * 3 * noise.tick_jitter_sigma
    assert np.max(np.abs(errs_v)) <= q_v * tol_ticks + 4 * noise.slip_sigma * 1.5 + 1e-9
    assert np.max(np.abs(errs_w)) <= 2 * q_v * tol_ticks / cfg.track_width_m + 4 * noise.slip_sigma * 1.5 + 1e-9
    # and on average they are unbiased
    assert abs(np.mean(errs_v)) < 0.2 * q_v + 0.01
    assert wheel_speeds(cfg, 1.0, 0.4) == pytest.approx((0.9, 1.1))


def test_encoder_counts_are_cumulative_and_forward_positive():
    cfg = UGVConfig()
    plant = UGVPlant(cfg, v0_m_s=1.0)
    plant.set_command(1.0, 0.0)
    enc = WheelEncoders(cfg, EncoderNoiseConfig(tick_jitter_sigma=0.0, slip_sigma=0.0), np.random.default_rng(1))
    enc.read(plant.state, 0.0)
    for _ in range(100):
        plant.step(0.01)
        r = enc.read(plant.state, 0.01)
    revs = 1.0 / (2 * math.pi * cfg.wheel_radius_m)
    assert r.left_ticks == r.right_ticks
    assert abs(r.left_ticks - revs * cfg.encoder_ticks_per_rev) <= 1


def test_grip_limit_is_an_option_and_off_means_not_limited():
    cfg = UGVConfig()
    v, w = 8.0, 0.9  # 7.2 m/s^2 lateral at the commanded rate
    rates = {}
    for name, limit in (("default", None), ("3", 3.0), ("2", 2.0), ("off", "off")):
        kw = {} if name == "default" else {"lateral_accel_limit_m_s2": None if limit == "off" else limit}
        p = UGVPlant(cfg, v0_m_s=v, **kw)
        p.set_command(v, w)
        rates[name] = np.array([s.omega_z for s in run(p, 2.0)])
    assert np.array_equal(rates["default"], rates["3"])  # the default is the vehicle's accel_max, as before
    assert rates["3"][-1] == pytest.approx(cfg.accel_max_m_s2 / v, rel=1e-9)
    assert rates["2"][-1] == pytest.approx(2.0 / v, rel=1e-9)
    assert rates["off"][-1] == pytest.approx(w, rel=1e-4)  # first-order response to the command, no cut
    assert rates["off"].max() > 2.0 * rates["3"].max()
    # below a_lat / w_max the option changes nothing
    slow = [UGVPlant(cfg, v0_m_s=2.0, **kw) for kw in ({}, {"lateral_accel_limit_m_s2": None})]
    for p in slow:
        p.set_command(2.0, 1.0)
    assert np.array_equal(*[np.array([s.omega_z for s in run(p, 1.0)]) for p in slow])
    with pytest.raises(ValueError, match="lateral_accel_limit_m_s2"):
        UGVPlant(cfg, lateral_accel_limit_m_s2=-1.0)
