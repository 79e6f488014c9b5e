"""Pitch gimbal servo: rate command theta_dot (rad/s) -> angle theta (rad).

theta = 0: optical axis along -z_B (straight down); positive theta tilts it toward +x_B
(``common.rotations.R_C_B``). The servo's actual rate follows the (rate-limited) command through a
first-order lag (``SimConfig.gimbal.time_constant_s``); the angle is clamped to the mechanical
range of ``VehicleConfig.gimbal``, and the rate is zeroed at a stop it pushes against.
"""

from __future__ import annotations

import math


from common.config import GimbalConfig
from common.mathutil import clamp
from sim.config import GimbalServoConfig


class GimbalServo:
    """State: ``angle_rad`` (theta) and ``rate_rad_s`` (actual theta_dot)."""

    def __init__(self, gimbal: GimbalConfig, servo: GimbalServoConfig, angle0_rad: float = 0.0):
        self.gimbal = gimbal
        self.servo = servo
        self.angle_rad = clamp(float(angle0_rad), gimbal.angle_min, gimbal.angle_max)
        self.rate_rad_s = 0.0
        self.rate_cmd_rad_s = 0.0

    def set_rate(self, rate_rad_s: float) -> None:
        """Hold a rate command (rad/s), clipped to +-rate_max; a non-finite command holds still."""
        r = float(rate_rad_s)
        if not math.isfinite(r):
            r = 0.0
        self.rate_cmd_rad_s = clamp(float(r), -self.gimbal.rate_max, self.gimbal.rate_max)

    def step(self, dt_s: float) -> float:
        """Advance dt_s (s); returns the new angle (rad). Exact first-order rate response; the angle
        integrates the mean rate over the step and stops at the range limits."""
        if dt_s <= 0.0:
            raise ValueError(f"dt_s must be positive, got {dt_s}")
        a = math.exp(-dt_s / self.servo.time_constant_s)
        r0, rc = self.rate_rad_s, self.rate_cmd_rad_s
        r1 = rc + (r0 - rc) * a
        # exact integral of the first-order rate over the step
        d_angle = rc * dt_s + (r0 - rc) * self.servo.time_constant_s * (1.0 - a)
        angle = self.angle_rad + d_angle
        lo, hi = self.gimbal.angle_min, self.gimbal.angle_max
        if angle >= hi:
            angle, r1 = hi, min(r1, 0.0)
        elif angle <= lo:
            angle, r1 = lo, max(r1, 0.0)
        self.angle_rad, self.rate_rad_s = angle, clamp(float(r1), -self.gimbal.rate_max, self.gimbal.rate_max)
        return self.angle_rad
