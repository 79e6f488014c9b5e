"""PX4's commander rules of the simulated vehicle, on its own clock (no sleeping)."""

import pytest

from sim.vehicle.commander import Commander
from sim.vehicle.config import Px4ParamsConfig
from uav_agent.mavlink import px4
from uav_agent.mavlink.px4 import MavResult


def make(**params):
    values = Px4ParamsConfig(**params).model_dump()
    return Commander(values.__getitem__)


def flying(c: Commander, now=0.0):
    assert c.arm(False, now) == MavResult.ACCEPTED
    c.update(now + 0.1, landed=False)
    return c


def test_offboard_refused_armed_without_setpoints_accepted_with_them():
    c = flying(make())
    assert c.set_mode(px4.OFFBOARD, 1.0) == MavResult.TEMPORARILY_REJECTED
    assert c.mode == px4.POSCTL
    c.setpoint_received(1.5)
    assert c.set_mode(px4.OFFBOARD, 1.6) == MavResult.ACCEPTED and c.mode == px4.OFFBOARD
    # a stream older than COM_OF_LOSS_T no longer counts
    c2 = flying(make(COM_OF_LOSS_T=0.5))
    c2.setpoint_received(1.0)
    assert c2.set_mode(px4.OFFBOARD, 1.6) == MavResult.TEMPORARILY_REJECTED


def test_disarmed_mode_change_allowed_but_arming_in_offboard_needs_setpoints():
    c = make()
    assert c.set_mode(px4.OFFBOARD, 0.0) == MavResult.ACCEPTED  # PX4: always allowed while disarmed
    assert c.arm(False, 0.1) == MavResult.TEMPORARILY_REJECTED
    c.setpoint_received(0.2)
    assert c.arm(False, 0.3) == MavResult.ACCEPTED


@pytest.mark.parametrize("action,first,final", [
    (4, px4.AUTO_LOITER, px4.AUTO_LAND),  # Land: hold COM_FAIL_ACT_T, then land
    (3, px4.AUTO_LOITER, px4.AUTO_RTL),
    (5, px4.AUTO_LOITER, px4.AUTO_LOITER),
    (0, px4.POSCTL, px4.POSCTL),  # fallbacks act at once
    (1, px4.ALTCTL, px4.ALTCTL),
])
def test_offboard_loss_failsafe(action, first, final):
    c = flying(make(COM_OF_LOSS_T=0.5, COM_OBL_RC_ACT=action, COM_FAIL_ACT_T=2.0))
    c.setpoint_received(1.0)
    assert c.set_mode(px4.OFFBOARD, 1.0) == MavResult.ACCEPTED
    c.update(1.4, landed=False)
    assert c.mode == px4.OFFBOARD  # still within COM_OF_LOSS_T
    c.update(1.6, landed=False)
    assert c.mode == first
    c.update(3.7, landed=False)
    assert c.mode == final
    # setpoints coming back do not restore OFFBOARD by themselves (PX4 clears on a mode change)
    c.setpoint_received(3.8)
    c.update(3.9, landed=False)
    assert c.mode == final
    assert c.set_mode(px4.OFFBOARD, 4.0) == MavResult.ACCEPTED and c.mode == px4.OFFBOARD


def test_offboard_loss_disarm_action_after_the_hold():
    c = flying(make(COM_OF_LOSS_T=0.5, COM_OBL_RC_ACT=7, COM_FAIL_ACT_T=1.0))
    c.setpoint_received(1.0)
    c.set_mode(px4.OFFBOARD, 1.0)
    c.update(1.6, landed=False)
    assert c.armed and c.mode == px4.AUTO_LOITER
    c.update(2.7, landed=False)
    assert not c.armed


def test_arming_and_disarming_rules():
    c = make(COM_DISARM_LAND=1.0, COM_DISARM_PRFLT=3.0)
    c.landed = False
    assert c.arm(False, 0.0) == MavResult.TEMPORARILY_REJECTED  # not landed
    c.landed = True
    assert c.set_mode(px4.AUTO_LAND, 0.0) == MavResult.ACCEPTED
    assert c.arm(False, 0.0) == MavResult.TEMPORARILY_REJECTED  # LAND prevents arming
    assert c.set_mode(px4.STABILIZED, 0.0) == MavResult.ACCEPTED
    assert c.arm(False, 0.0) == MavResult.TEMPORARILY_REJECTED  # needs sticks
    assert c.arm(True, 0.0) == MavResult.ACCEPTED  # forced
    assert c.set_mode(px4.MANUAL, 0.1) == MavResult.TEMPORARILY_REJECTED  # armed: cannot run
    c.update(0.5, landed=False)
    assert c.disarm(False, 0.6) == MavResult.TEMPORARILY_REJECTED  # in the air
    c.update(1.0, landed=True)
    c.update(1.9, landed=True)
    assert c.armed
    c.update(2.1, landed=True)
    assert not c.armed  # COM_DISARM_LAND after landing


def test_preflight_auto_disarm_and_takeoff_to_loiter():
    c = make(COM_DISARM_PRFLT=2.0)
    c.arm(False, 0.0)
    c.update(1.9, landed=True)
    assert c.armed
    c.update(2.1, landed=True)
    assert not c.armed
    c.arm(False, 3.0)
    assert c.takeoff(3.0) == MavResult.ACCEPTED and c.mode == px4.AUTO_TAKEOFF
    c.update(3.5, landed=False)
    c.update(4.0, landed=False, takeoff_done=True)
    assert c.mode == px4.AUTO_LOITER
    assert c.land(4.1) == MavResult.ACCEPTED and c.mode == px4.AUTO_LAND


def test_termination_is_final():
    c = flying(make())
    c.terminate(1.0)
    assert not c.armed and c.mode == px4.TERMINATION
    assert c.set_mode(px4.POSCTL, 2.0) == MavResult.TEMPORARILY_REJECTED
