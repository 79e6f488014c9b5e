"""Pitch-gimbal drivers behind one interface, selected by ``MavlinkLinkConfig.gimbal``.

``GimbalDriver.set_angle(theta)`` / ``set_rate(theta_dot)`` command the paper's gimbal angle theta
(rad, 0 = optical axis along -z_B, positive toward +x_B) or its rate (rad/s); ``feedback()`` is the
latest ``GimbalFeedback`` (theta, rate, stamp) or None. Non-finite commands are refused (False,
counted in ``counters()``), never sent.

- ``MavlinkGimbalV2``: MAVLink gimbal protocol v2. GIMBAL_MANAGER_SET_PITCHYAW to the gimbal
  manager (PX4's autopilot), pitch phi = theta - pi/2 relative to the vehicle (flags without
  PITCH_LOCK; yaw in the vehicle frame), NaN in the unused fields (yaw, and the angle or the rate);
  feedback: GIMBAL_DEVICE_ATTITUDE_STATUS converted by the link (``frames.gimbal_angle_from_device_q``).
  ``configure()`` takes primary control (MAV_CMD_DO_GIMBAL_MANAGER_CONFIGURE with our ids).
- ``ServoGimbal``: a plain servo on an autopilot output through MAV_CMD_DO_SET_ACTUATOR (param
  ``actuator`` of group ``actuator_group``), the angle range mapped linearly to [-1, 1]; a rate is
  integrated into an angle command (steps of at most ``max_step_s``). The feedback is that
  commanded angle, not a measurement: the servo's lag, slip or a stall are invisible to it.
"""

from __future__ import annotations

import math
import time
from abc import ABC, abstractmethod
from collections import Counter
from typing import TYPE_CHECKING

from uav_agent.mavlink import frames
from uav_agent.mavlink._pymavlink import mavlink
from uav_agent.mavlink.config import GimbalDriverConfig, GimbalV2Config, ServoGimbalConfig

if TYPE_CHECKING:
    from uav_agent.mavlink.link import GimbalFeedback, MavlinkLink

NAN = math.nan
V2_FLAGS = mavlink.GIMBAL_MANAGER_FLAGS_YAW_IN_VEHICLE_FRAME  # pitch follows the body: no PITCH_LOCK


def angle_to_actuator(gimbal_angle_rad: float, angle_min_rad: float, angle_max_rad: float) -> float:
    """theta (rad) -> actuator value in [-1, 1]: angle_min -> -1, angle_max -> +1 (clipped)."""
    u = 2.0 * (float(gimbal_angle_rad) - angle_min_rad) / (angle_max_rad - angle_min_rad) - 1.0
    return min(1.0, max(-1.0, u))


def actuator_to_angle(value: float, angle_min_rad: float, angle_max_rad: float) -> float:
    """Actuator value in [-1, 1] (clipped) -> theta (rad)."""
    v = min(1.0, max(-1.0, float(value)))
    return angle_min_rad + 0.5 * (v + 1.0) * (angle_max_rad - angle_min_rad)


class GimbalDriver(ABC):
    """A pitch gimbal commanded through the flight-controller link."""

    name: str = "gimbal"

    def __init__(self):
        self._counts: Counter[str] = Counter({"commands": 0, "rejected": 0})

    @abstractmethod
    def set_angle(self, gimbal_angle_rad: float) -> bool:
        """Command theta (rad)."""

    @abstractmethod
    def set_rate(self, gimbal_rate_rad_s: float) -> bool:
        """Command theta_dot (rad/s)."""

    @abstractmethod
    def feedback(self) -> "GimbalFeedback | None":
        """The latest angle / rate known (see the class for what it measures)."""

    def configure(self) -> None:  # noqa: B027 - optional
        """Take control of the gimbal where the protocol asks for it."""

    def counters(self) -> dict[str, int]:
        return dict(self._counts)

    def _refuse(self, value: float) -> bool:
        if math.isfinite(value):
            return False
        self._counts["rejected"] += 1
        return True


class MavlinkGimbalV2(GimbalDriver):
    name = "mavlink_v2"

    def __init__(self, cfg: GimbalV2Config, link: "MavlinkLink"):
        super().__init__()
        self.cfg = cfg
        self.link = link

    def _pitchyaw(self, pitch: float, pitch_rate: float) -> bool:
        msg = self.link.conn.mav.gimbal_manager_set_pitchyaw_encode(
            self.link._require_target(), self.cfg.manager_component, V2_FLAGS, self.cfg.gimbal_device_id,
            pitch, NAN, pitch_rate, NAN)
        ok = self.link.send_message(msg)
        self._counts["commands"] += int(ok)
        return ok

    def set_angle(self, gimbal_angle_rad: float) -> bool:
        if self._refuse(float(gimbal_angle_rad)):
            return False
        return self._pitchyaw(frames.pitch_from_gimbal_angle(gimbal_angle_rad), NAN)

    def set_rate(self, gimbal_rate_rad_s: float) -> bool:
        if self._refuse(float(gimbal_rate_rad_s)):
            return False
        return self._pitchyaw(NAN, float(gimbal_rate_rad_s))  # d(phi)/dt == d(theta)/dt

    def feedback(self):
        return self.link.gimbal_device()

    def configure(self) -> None:
        """MAV_CMD_DO_GIMBAL_MANAGER_CONFIGURE: primary control = us (sysid, compid); secondary
        unchanged (-1); the gimbal device id in param7."""
        cfg = self.link.cfg
        self.link.command(mavlink.MAV_CMD_DO_GIMBAL_MANAGER_CONFIGURE,
                          (float(cfg.source_system), float(cfg.source_component), -1.0, -1.0, 0.0, 0.0,
                           float(self.cfg.gimbal_device_id)), target_component=self.cfg.manager_component)


class ServoGimbal(GimbalDriver):
    name = "servo"

    def __init__(self, cfg: ServoGimbalConfig, link: "MavlinkLink", clock=time.monotonic):
        super().__init__()
        self.cfg = cfg
        self.link = link
        self._clock = clock
        self.lo, self.hi = math.radians(cfg.angle_min_deg), math.radians(cfg.angle_max_deg)
        self.angle_cmd = math.radians(cfg.initial_angle_deg)
        self.rate_cmd = 0.0
        self._last_t: float | None = None
        self._stamp = 0.0

    def _send(self, angle: float) -> bool:
        values = [NAN] * 6
        values[self.cfg.actuator - 1] = angle_to_actuator(angle, self.lo, self.hi)
        msg = self.link.conn.mav.command_long_encode(
            self.link._require_target(), self.link.cfg.target_component, mavlink.MAV_CMD_DO_SET_ACTUATOR, 0,
            *values, float(self.cfg.actuator_group))
        ok = self.link.send_message(msg)
        self._counts["commands"] += int(ok)
        self._stamp = self.link._now()
        return ok

    def set_angle(self, gimbal_angle_rad: float) -> bool:
        if self._refuse(float(gimbal_angle_rad)):
            return False
        self.angle_cmd = min(self.hi, max(self.lo, float(gimbal_angle_rad)))
        self.rate_cmd = 0.0
        self._last_t = self._clock()
        return self._send(self.angle_cmd)

    def set_rate(self, gimbal_rate_rad_s: float) -> bool:
        if self._refuse(float(gimbal_rate_rad_s)):
            return False
        now = self._clock()
        dt = 0.0 if self._last_t is None else min(self.cfg.max_step_s, max(0.0, now - self._last_t))
        self._last_t = now
        # integrate the rate held since the previous command, then hold the new one
        self.angle_cmd = min(self.hi, max(self.lo, self.angle_cmd + self.rate_cmd * dt))
        self.rate_cmd = float(gimbal_rate_rad_s)
        return self._send(self.angle_cmd)

    def feedback(self):
        from uav_agent.mavlink.link import GimbalFeedback

        return GimbalFeedback(self._stamp, 0, self.angle_cmd, self.rate_cmd, "commanded")


def make_gimbal(cfg: GimbalDriverConfig, link: "MavlinkLink") -> GimbalDriver:
    if isinstance(cfg, ServoGimbalConfig):
        return ServoGimbal(cfg, link)
    return MavlinkGimbalV2(cfg, link)
