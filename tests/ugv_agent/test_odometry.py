"""ugv_agent.odometry against the simulator's truth (sim.ugv plant + encoders).

Accuracy bounds (``ugv_agent.odometry.ESTIMATOR_RMSE_BOUNDS``), at 50 Hz readings with the
encoders of configs/sim.yaml (2048 ticks/rev quantization, 0.5 tick jitter per read, 0.2 % slip)
and the vehicle of configs/vehicle.yaml, over 3 x 120 s of random commands every 10 s drawn
uniformly over the whole envelope (speed +-10 m/s, yaw rate +-1 rad/s, the plant's 3 m/s^2
accel/grip limits): RMSE v_x <= 0.03 m/s, a_x <= 0.30 m/s^2, omega_z <= 0.04 rad/s
(measured ~0.018 / 0.22 / 0.024). a_x's error is mostly the filter lag at command steps, where
the truth a_x jumps by up to 3 m/s^2; away from them (1.5 s after a step) a_x <= 0.20 m/s^2
(measured ~0.12).
"""

import math

import numpy as np
import pytest
from scipy import signal

from common.config import UGVConfig, load_vehicle
from sim.config import EncoderNoiseConfig, load_sim_config
from sim.ugv import EncoderReading as SimReading
from sim.ugv import UGVPlant, WheelEncoders
from ugv_agent.odometry import (
    ESTIMATOR_RMSE_BOUNDS,
    DiffDriveOdometry,
    EncoderReading,
    OdometryConfig,
    SOSFilter,
    butter_sos,
    estimate_log,
)

VEHICLE = load_vehicle()
UGV = VEHICLE.ugv
ENCODER_HZ = 50.0
PHYSICS_DT_S = 0.01
COMMAND_PERIOD_S = 10.0
TRIAL_S = 120.0


CORNERS = [(1, 1), (-1, -1), (1, -1), (-1, 1)]  # (speed, yaw-rate) signs at the envelope's limits


def simulate(seed: int, noise: EncoderNoiseConfig, trial_s=TRIAL_S, period_s=COMMAND_PERIOD_S):
    """Readings at 50 Hz and the truth (t, v_x, a_x, omega_z) at each reading. The first two
    commands are envelope corners (full speed, full yaw rate: the plant then limits |v w| by
    grip), the rest uniform over the envelope."""
    rng = np.random.default_rng(seed)
    plant = UGVPlant(UGV)
    enc = WheelEncoders(UGV, noise, np.random.default_rng(seed + 1000))
    n_sub = int(round(1.0 / ENCODER_HZ / PHYSICS_DT_S))
    every = int(round(period_s * ENCODER_HZ))
    readings, truth = [], []
    k = 0
    while plant.state.t_s < trial_s - 1e-9:
        if k % every == 0:
            if k // every < 2:
                sv, sw = CORNERS[(seed + k // every) % len(CORNERS)]
                plant.set_command(sv * UGV.speed_max_m_s, sw * UGV.yaw_rate_max_rad_s)
            else:
                plant.set_command(rng.uniform(-UGV.speed_max_m_s, UGV.speed_max_m_s),
                                  rng.uniform(-UGV.yaw_rate_max_rad_s, UGV.yaw_rate_max_rad_s))
        for _ in range(n_sub):
            s = plant.step(PHYSICS_DT_S)
        readings.append(enc.read(s, n_sub * PHYSICS_DT_S))
        truth.append((s.t_s, s.v_x, s.a_x, s.omega_z))
        k += 1
    return readings, np.array(truth)


def rmse(a, b):
    return float(math.sqrt(np.mean((np.asarray(a) - np.asarray(b)) ** 2)))


@pytest.fixture(scope="module")
def trials():
    noise = load_sim_config().encoders
    return [simulate(seed, noise) for seed in range(3)]


def test_rmse_against_truth_across_the_envelope(trials):
    for readings, truth in trials:
        log = estimate_log(readings, UGV, OdometryConfig())
        assert len(log) == len(readings)
        m = log.valid
        assert m.mean() > 0.98  # invalid only while warming up
        assert np.abs(truth[:, 1]).max() > 0.95 * UGV.speed_max_m_s  # the envelope was reached
        assert np.abs(truth[:, 2]).max() == pytest.approx(UGV.accel_max_m_s2, rel=0.01)
        assert np.abs(truth[:, 3]).max() > 0.8 * UGV.yaw_rate_max_rad_s
        assert truth[:, 1].min() < 0 < truth[:, 1].max()
        err = {
            "v_x": rmse(log.v_x[m], truth[m, 1]),
            "a_x": rmse(log.a_x[m], truth[m, 2]),
            "omega_z": rmse(log.omega_z[m], truth[m, 3]),
        }
        print("RMSE", {k: round(v, 4) for k, v in err.items()})
        for name, bound in ESTIMATOR_RMSE_BOUNDS.items():
            assert err[name] <= bound, (name, err[name], bound)
        steady = m & (truth[:, 0] % COMMAND_PERIOD_S > 1.5)
        assert rmse(log.a_x[steady], truth[steady, 2]) <= 0.20


def test_constant_motion_without_noise_is_exact():
    """Constant wheel speeds: v_x and omega_z exact up to one tick per reading, a_x ~ 0."""
    cfg = OdometryConfig()
    odo = DiffDriveOdometry(UGV, cfg)
    v_l, v_r = 1.0, 2.0  # m/s
    ticks_per_m = UGV.encoder_ticks_per_rev / (2 * math.pi * UGV.wheel_radius_m)
    est = None
    for k in range(200):
        t = k / ENCODER_HZ
        est = odo.update(EncoderReading(t, int(v_l * t * ticks_per_m), int(v_r * t * ticks_per_m)))
    tick_speed = ENCODER_HZ / ticks_per_m  # m/s of one tick per reading
    assert est.valid
    assert est.v_x == pytest.approx(1.5, abs=tick_speed)
    assert est.omega_z == pytest.approx((v_r - v_l) / UGV.track_width_m, abs=2 * tick_speed / UGV.track_width_m)
    assert abs(est.a_x) < 2 * tick_speed * ENCODER_HZ * 0.2


def test_batch_equals_live_and_accepts_all_reading_types(trials):
    readings, _ = trials[0]
    readings = readings[:500]
    live = DiffDriveOdometry(UGV)
    rows = [live.update(r) for r in readings]
    log = estimate_log(readings, UGV)
    arrays = estimate_log(None, UGV, stamp_s=[r.stamp_s for r in readings],
                          left_ticks=[r.left_ticks for r in readings], right_ticks=[r.right_ticks for r in readings])
    for lg in (log, arrays):
        np.testing.assert_array_equal(lg.a_x, [e.a_x for e in rows])
        np.testing.assert_array_equal(lg.omega_z, [e.omega_z for e in rows])
        np.testing.assert_array_equal(lg.valid, [e.valid for e in rows])
    assert isinstance(readings[0], SimReading)
    with pytest.raises(ValueError, match="match"):
        estimate_log(None, UGV, stamp_s=[0, 1], left_ticks=[0], right_ticks=[0])


def test_sos_filter_matches_scipy_sosfilt():
    sos = butter_sos(4, 5.0, 50.0)
    x = np.random.default_rng(0).standard_normal(300)
    f = SOSFilter(sos)
    y = [f.step(v) for v in x]
    np.testing.assert_allclose(y, signal.sosfilt(sos, x), atol=1e-12)
    f.reset(2.0)  # steady state for a constant input
    assert f.step(2.0) == pytest.approx(2.0)


def test_validity_warmup_gaps_and_bad_stamps():
    cfg = OdometryConfig(accel_warmup_s=0.1, max_gap_s=0.2)
    odo = DiffDriveOdometry(UGV, cfg)
    first = odo.update(EncoderReading(0.0, 0, 0))
    assert not (first.v_x_valid or first.a_x_valid or first.omega_z_valid)
    e = odo.update(EncoderReading(0.02, 10, 10))
    assert e.v_x_valid and e.omega_z_valid and not e.a_x_valid
    for k in range(2, 8):
        e = odo.update(EncoderReading(0.02 * k, 10 * k, 10 * k))
    assert e.valid
    same = odo.update(EncoderReading(0.14, 70, 70))  # stamp does not increase: dropped
    assert same is e and odo.rejected == 1
    after_gap = odo.update(EncoderReading(1.0, 500, 500))  # 0.86 s gap: restart
    assert odo.resets == 1 and not after_gap.v_x_valid
    assert odo.update(EncoderReading(1.02, 510, 510)).v_x_valid


def test_cutoff_must_be_below_nyquist():
    from common.config import ConfigError, parse_config

    with pytest.raises(ConfigError, match="accel_cutoff_hz"):
        parse_config({"sample_rate_hz": 50.0, "accel_cutoff_hz": 30.0}, OdometryConfig)
    with pytest.raises(ConfigError, match="yaw_rate_cutoff_hz"):
        parse_config({"sample_rate_hz": 10.0, "yaw_rate_cutoff_hz": 8.0}, OdometryConfig)


def test_geometry_comes_from_the_config():
    odo = DiffDriveOdometry(UGVConfig(wheel_radius_m=0.2, track_width_m=1.0, encoder_ticks_per_rev=100))
    assert odo.m_per_tick == pytest.approx(2 * math.pi * 0.2 / 100)
