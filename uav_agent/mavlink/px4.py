"""PX4 specifics on the wire: custom flight modes, parameter value encoding, command results.

Custom mode (HEARTBEAT.custom_mode, MAV_CMD_DO_SET_MODE params 2/3), from PX4's
``src/modules/commander/px4_custom_mode.h``: ``custom_mode = main_mode << 16 | sub_mode << 24``
(bytes 2 and 3 of the uint32), valid when ``base_mode`` has MAV_MODE_FLAG_CUSTOM_MODE_ENABLED.

Parameters: PX4 sends integer parameters byte-wise in PARAM_VALUE's float field (it advertises
MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE): the int32's four bytes reinterpreted as a float32.
``decode_param`` / ``encode_param`` do that for every MAV_PARAM_TYPE.
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass
from enum import IntEnum

MAV_MODE_FLAG_CUSTOM_MODE_ENABLED = 1
MAV_MODE_FLAG_SAFETY_ARMED = 128


class MainMode(IntEnum):
    MANUAL = 1
    ALTCTL = 2
    POSCTL = 3
    AUTO = 4
    ACRO = 5
    OFFBOARD = 6
    STABILIZED = 7
    RATTITUDE = 8  # legacy
    SIMPLE = 9  # reserved
    TERMINATION = 10


class AutoSubMode(IntEnum):
    READY = 1
    TAKEOFF = 2
    LOITER = 3
    MISSION = 4
    RTL = 5
    LAND = 6
    FOLLOW_TARGET = 8
    PRECLAND = 9


@dataclass(frozen=True)
class Px4Mode:
    """A PX4 flight mode: main mode and sub mode (0 unless AUTO)."""

    main: int
    sub: int = 0

    @property
    def custom_mode(self) -> int:
        return (self.main & 0xFF) << 16 | (self.sub & 0xFF) << 24

    @property
    def name(self) -> str:
        try:
            main = MainMode(self.main).name
        except ValueError:
            return f"UNKNOWN({self.main},{self.sub})"
        if self.main == MainMode.AUTO:
            try:
                return f"AUTO.{AutoSubMode(self.sub).name}"
            except ValueError:
                return f"AUTO.UNKNOWN({self.sub})"
        return main

    @property
    def is_offboard(self) -> bool:
        return self.main == MainMode.OFFBOARD

    def __str__(self) -> str:
        return self.name


OFFBOARD = Px4Mode(MainMode.OFFBOARD)
POSCTL = Px4Mode(MainMode.POSCTL)
ALTCTL = Px4Mode(MainMode.ALTCTL)
STABILIZED = Px4Mode(MainMode.STABILIZED)
MANUAL = Px4Mode(MainMode.MANUAL)
AUTO_TAKEOFF = Px4Mode(MainMode.AUTO, AutoSubMode.TAKEOFF)
AUTO_LOITER = Px4Mode(MainMode.AUTO, AutoSubMode.LOITER)
AUTO_LAND = Px4Mode(MainMode.AUTO, AutoSubMode.LAND)
AUTO_RTL = Px4Mode(MainMode.AUTO, AutoSubMode.RTL)
AUTO_READY = Px4Mode(MainMode.AUTO, AutoSubMode.READY)
TERMINATION = Px4Mode(MainMode.TERMINATION)

MODES_BY_NAME = {m.name: m for m in (OFFBOARD, POSCTL, ALTCTL, STABILIZED, MANUAL, AUTO_TAKEOFF, AUTO_LOITER,
                                     AUTO_LAND, AUTO_RTL, AUTO_READY, TERMINATION)}


def decode_custom_mode(custom_mode: int) -> Px4Mode:
    """HEARTBEAT.custom_mode (uint32) -> Px4Mode."""
    return Px4Mode((int(custom_mode) >> 16) & 0xFF, (int(custom_mode) >> 24) & 0xFF)


def mode_from_name(name: str) -> Px4Mode:
    """'OFFBOARD', 'POSCTL', 'AUTO.LOITER', 'AUTO.LAND', ... -> Px4Mode (ValueError if unknown)."""
    try:
        return MODES_BY_NAME[name.upper()]
    except KeyError:
        raise ValueError(f"unknown PX4 mode {name!r} (known: {', '.join(sorted(MODES_BY_NAME))})") from None


def is_armed(base_mode: int) -> bool:
    return bool(int(base_mode) & MAV_MODE_FLAG_SAFETY_ARMED)


# ------------------------------------------------------------------ parameters

# MAV_PARAM_TYPE
PARAM_UINT8, PARAM_INT8, PARAM_UINT16, PARAM_INT16, PARAM_UINT32, PARAM_INT32 = 1, 2, 3, 4, 5, 6
PARAM_REAL32 = 9
_INT_FORMATS = {PARAM_UINT8: "<B", PARAM_INT8: "<b", PARAM_UINT16: "<H", PARAM_INT16: "<h",
                PARAM_UINT32: "<I", PARAM_INT32: "<i"}


def decode_param(value: float, param_type: int) -> float | int:
    """PARAM_VALUE.param_value (a float32) -> the parameter's value, byte-wise for integer types."""
    if param_type == PARAM_REAL32:
        return float(value)
    fmt = _INT_FORMATS.get(int(param_type))
    if fmt is None:
        raise ValueError(f"unsupported MAV_PARAM_TYPE {param_type}")
    raw = struct.pack("<f", value)
    size = struct.calcsize(fmt)
    return struct.unpack(fmt, raw[:size])[0]


def encode_param(value: float | int, param_type: int) -> float:
    """A parameter's value -> the float32 PARAM_VALUE / PARAM_SET carry (byte-wise for integers)."""
    if param_type == PARAM_REAL32:
        v = float(value)
        if not math.isfinite(v):
            raise ValueError(f"non-finite parameter value {value}")
        return v
    fmt = _INT_FORMATS.get(int(param_type))
    if fmt is None:
        raise ValueError(f"unsupported MAV_PARAM_TYPE {param_type}")
    raw = struct.pack(fmt, int(value)).ljust(4, b"\x00")
    return struct.unpack("<f", raw)[0]


# ------------------------------------------------------------------ command results


class MavResult(IntEnum):
    ACCEPTED = 0
    TEMPORARILY_REJECTED = 1
    DENIED = 2
    UNSUPPORTED = 3
    FAILED = 4
    IN_PROGRESS = 5
    CANCELLED = 6


def result_name(result: int | None) -> str:
    if result is None:
        return "NO_ACK"
    try:
        return MavResult(result).name
    except ValueError:
        return f"RESULT_{result}"


# Parameter names the agent reads (PX4 meanings):
MPC_THR_HOVER = "MPC_THR_HOVER"  # hover thrust, normalized [0.1, 0.8]
COM_OF_LOSS_T = "COM_OF_LOSS_T"  # offboard setpoint timeout (s)
COM_OBL_RC_ACT = "COM_OBL_RC_ACT"  # offboard-loss action (0 Position, 1 Altitude, 2 Stabilized, 3 Return,
#                                    4 Land, 5 Hold, 6 Terminate, 7 Disarm; PX4 failsafe.cpp)
FORCE_ARM_DISARM_MAGIC = 21196  # MAV_CMD_COMPONENT_ARM_DISARM param2: skip checks (PX4 Commander.cpp)

OFFBOARD_LOSS_ACTION_NAMES = {0: "Position", 1: "Altitude", 2: "Stabilized", 3: "Return", 4: "Land", 5: "Hold",
                              6: "Terminate", 7: "Disarm"}
# Without a pilot on RC sticks, only actions the vehicle flies by itself are safe for an offboard
# agent: Return, Land, Hold. Position / Altitude / Stabilized expect a pilot; Terminate and Disarm
# drop the vehicle.
SAFE_OFFBOARD_LOSS_ACTIONS = frozenset({3, 4, 5})


def offboard_failsafe_problems(loss_timeout_s: float, loss_action: int, max_timeout_s: float = 2.0,
                               safe_actions: frozenset[int] = SAFE_OFFBOARD_LOSS_ACTIONS) -> list[str]:
    """Reasons (empty if none) why COM_OF_LOSS_T / COM_OBL_RC_ACT are unsafe to arm with: a
    timeout outside (0, max_timeout_s] s, or an action outside ``safe_actions``."""
    problems = []
    if not (math.isfinite(loss_timeout_s) and 0.0 < loss_timeout_s <= max_timeout_s):
        problems.append(f"COM_OF_LOSS_T = {loss_timeout_s:g} s (must be in (0, {max_timeout_s:g}] s)")
    if int(loss_action) not in safe_actions:
        name = OFFBOARD_LOSS_ACTION_NAMES.get(int(loss_action), "unknown")
        allowed = ", ".join(f"{a} ({OFFBOARD_LOSS_ACTION_NAMES[a]})" for a in sorted(safe_actions))
        problems.append(f"COM_OBL_RC_ACT = {loss_action} ({name}); use {allowed}")
    return problems
