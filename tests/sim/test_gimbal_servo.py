import math

import pytest

from common.config import GimbalConfig
from sim.config import GimbalServoConfig
from sim.gimbal import GimbalServo

DT = 0.01


def test_rate_is_limited_and_lagged():
    g = GimbalConfig()
    servo = GimbalServoConfig(time_constant_s=0.03)
    s = GimbalServo(g, servo, 0.0)
    s.set_rate(100.0)
    assert s.rate_cmd_rad_s == pytest.approx(g.rate_max)
    s.step(DT)
    assert s.rate_rad_s == pytest.approx(g.rate_max * (1 - math.exp(-DT / 0.03)))
    for _ in range(20):
        s.step(DT)
    assert s.rate_rad_s <= g.rate_max + 1e-12
    assert s.rate_rad_s == pytest.approx(g.rate_max, rel=1e-3)
    # angle = exact integral of the first-order rate
    t = 21 * DT
    expected = g.rate_max * (t - 0.03 * (1 - math.exp(-t / 0.03)))
    assert s.angle_rad == pytest.approx(expected, rel=1e-9)


def test_range_is_clamped_and_rate_stops_at_the_limit():
    g = GimbalConfig()
    s = GimbalServo(g, GimbalServoConfig(), 0.0)
    s.set_rate(-g.rate_max)
    for _ in range(200):
        s.step(DT)
        assert g.angle_min - 1e-12 <= s.angle_rad <= g.angle_max + 1e-12
    assert s.angle_rad == pytest.approx(g.angle_min)
    assert s.rate_rad_s == 0.0
    # leaving the stop works at once
    s.set_rate(0.5)
    s.step(DT)
    assert s.angle_rad > g.angle_min


def test_initial_angle_is_clamped_and_nan_holds():
    g = GimbalConfig()
    s = GimbalServo(g, GimbalServoConfig(), 10.0)
    assert s.angle_rad == pytest.approx(g.angle_max)
    s.set_rate(float("nan"))
    s.step(DT)
    assert s.angle_rad == pytest.approx(g.angle_max)
