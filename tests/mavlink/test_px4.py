"""PX4 custom modes and parameter encoding."""

import math
import struct

import pytest

from uav_agent.mavlink import px4
from uav_agent.mavlink._pymavlink import mavutil


@pytest.mark.parametrize("mode", list(px4.MODES_BY_NAME.values()), ids=lambda m: m.name)
def test_custom_mode_round_trip_and_agrees_with_pymavlink(mode):
    assert px4.decode_custom_mode(mode.custom_mode) == mode
    assert px4.mode_from_name(mode.name) == mode
    base = px4.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    name = mavutil.interpret_px4_mode(base, mode.custom_mode)  # pymavlink's own table
    ours = {"AUTO.LOITER": "LOITER", "AUTO.LAND": "LAND", "AUTO.TAKEOFF": "TAKEOFF", "AUTO.RTL": "RTL",
            "AUTO.READY": "READY", "STABILIZED": "STABILIZED"}.get(mode.name, mode.name)
    if name != "UNKNOWN":
        assert name == ours


def test_offboard_encoding_and_names():
    assert px4.OFFBOARD.custom_mode == 6 << 16
    assert px4.AUTO_LAND.custom_mode == (4 << 16) | (6 << 24)
    assert px4.decode_custom_mode((4 << 16) | (3 << 24)).name == "AUTO.LOITER"
    assert px4.decode_custom_mode(6 << 16).is_offboard
    assert px4.decode_custom_mode(99 << 16).name.startswith("UNKNOWN")
    with pytest.raises(ValueError):
        px4.mode_from_name("AUTO.MISSIONX")
    assert px4.is_armed(128 | 1) and not px4.is_armed(1)


def test_params_bytewise_like_px4():
    # INT32 4 travels as the float whose bytes are int32 4 (a denormal), not as 4.0
    wire = px4.encode_param(4, px4.PARAM_INT32)
    assert struct.pack("<f", wire) == struct.pack("<i", 4)
    assert px4.decode_param(wire, px4.PARAM_INT32) == 4
    for v in (-7, 0, 1, 123456):
        assert px4.decode_param(px4.encode_param(v, px4.PARAM_INT32), px4.PARAM_INT32) == v
    assert px4.decode_param(px4.encode_param(0.4, px4.PARAM_REAL32), px4.PARAM_REAL32) == pytest.approx(0.4)
    with pytest.raises(ValueError):
        px4.encode_param(math.nan, px4.PARAM_REAL32)
    with pytest.raises(ValueError):
        px4.decode_param(1.0, 42)


def test_result_names():
    assert px4.result_name(0) == "ACCEPTED"
    assert px4.result_name(1) == "TEMPORARILY_REJECTED"
    assert px4.result_name(None) == "NO_ACK"


def test_offboard_failsafe_check():
    assert px4.offboard_failsafe_problems(1.0, 4) == []
    assert px4.offboard_failsafe_problems(0.5, 5) == []
    assert "COM_OBL_RC_ACT = 0 (Position)" in px4.offboard_failsafe_problems(1.0, 0)[0]
    assert len(px4.offboard_failsafe_problems(0.0, 7)) == 2
    assert "COM_OF_LOSS_T" in px4.offboard_failsafe_problems(math.inf, 4)[0]
