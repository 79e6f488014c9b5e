"""The UAV pipeline's contract with a controller: inputs in, a sanitized command out."""

import math

import numpy as np
import pytest

from common.config import VehicleConfig
from common.interfaces import Command, UGVMotion
from common.model import IX_THETA, NX
from uav_agent.pipeline import Perception, RelativeStateMeasurement, UAVPipeline
from uav_agent.setpoint import SetpointLimits, sanitize

VEH = VehicleConfig()
LIMITS = SetpointLimits.from_vehicle(VEH, 0.01)


class Scripted:
    """A controller that returns a given command and keeps the observations it saw."""

    name = "scripted"

    def __init__(self, cmd: Command):
        self.cmd, self.seen = cmd, []

    def reset(self, t_s):
        self.seen = []

    def step(self, obs):
        self.seen.append(obs)
        return self.cmd


def state(theta=0.0):
    x = np.zeros(NX)
    x[6] = 1.0
    x[2] = 2.0
    x[IX_THETA] = theta
    return x


def hover(**kw):
    return Command(**{"thrust_m_s2": 9.81, "omega_B": np.zeros(3), "gimbal_rate": 0.0, **kw})


def test_truth_perception_passes_the_measurement_and_keeps_a_pruned_ugv_history():
    ctrl = Scripted(hover())
    p = UAVPipeline(ctrl, "truth", LIMITS, ugv_history_s=0.5)
    assert p.step(0.0).status == "no_state" and p.counters.no_state == 1 and not ctrl.seen
    for k in range(60):
        assert p.on_ugv_motion(UGVMotion(0.02 * k, 1.0, 0.0, 0.1))
    assert not p.on_ugv_motion(UGVMotion(0.5, 1.0, 0.0, 0.1))  # older than the newest: rejected
    assert not p.on_ugv_motion(UGVMotion(5.0, math.nan, 0.0, 0.1))
    assert p.counters.ugv_rejected == 2
    p.on_relative_state(RelativeStateMeasurement(1.18, state(), True))
    p.step(1.2)
    obs = ctrl.seen[-1]
    stamps = [m.stamp_s for m in obs.ugv_history]
    assert stamps[0] >= 1.2 - 0.5 - 1e-9 and stamps[-1] == pytest.approx(1.18) and obs.target_visible
    assert obs.time_since_seen_s == 0.0 and np.array_equal(obs.x_rel, state())
    p.on_relative_state(RelativeStateMeasurement(1.3, state(), False))
    p.step(1.5)
    assert ctrl.seen[-1].time_since_seen_s == pytest.approx(1.5 - 1.18)


def test_every_command_is_sanitized_and_counted():
    p = UAVPipeline(Scripted(hover(thrust_m_s2=math.nan)), Perception.TRUTH, LIMITS)
    p.on_relative_state(RelativeStateMeasurement(0.0, state(), True))
    cmd = p.step(0.0)
    assert cmd.thrust_m_s2 == pytest.approx(9.81) and np.all(cmd.omega_B == 0) and cmd.gimbal_rate == 0.0
    assert p.counters.nonfinite_setpoints == 1 and p.last_raw_command.status == "ok"
    p2 = UAVPipeline(Scripted(hover(omega_B=np.array([5.0, 0.0, -5.0]), gimbal_rate=10.0)), "truth", LIMITS)
    p2.on_relative_state(RelativeStateMeasurement(0.0, state(), True))
    cmd = p2.step(0.0)
    r = VEH.quadrotor.body_rate_max_rad_s
    assert np.allclose(cmd.omega_B, [r, 0.0, -r]) and cmd.gimbal_rate == pytest.approx(VEH.gimbal.rate_max)
    assert p2.counters.envelope_violations == 3


def test_the_gimbal_rate_never_leaves_the_angle_range_within_a_period():
    g = VEH.gimbal
    near_max = g.angle_max - 0.01
    res = sanitize(hover(gimbal_rate=3.0), LIMITS, near_max)
    assert near_max + res.command.gimbal_rate * LIMITS.period_s <= g.angle_max + 1e-12 and res.violations == 1
    past_max = sanitize(hover(gimbal_rate=0.5), LIMITS, g.angle_max + 0.01)
    assert past_max.command.gimbal_rate == 0.0  # no further out, but no forced return either
    back = sanitize(hover(gimbal_rate=-0.5), LIMITS, g.angle_max + 0.01)
    assert back.command.gimbal_rate == -0.5 and back.violations == 0
    inside = sanitize(hover(gimbal_rate=0.3), LIMITS, 0.0)
    assert inside.violations == 0 and inside.command.gimbal_rate == 0.3


def test_tags_perception_needs_its_parts():
    with pytest.raises(ValueError, match="detector and an estimator"):
        UAVPipeline(Scripted(hover()), "tags", LIMITS)
