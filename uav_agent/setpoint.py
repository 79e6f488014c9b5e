"""The one sanitizer every outgoing setpoint passes: finite, and inside the vehicle's envelope.

A ``Command`` (mass-normalized thrust T m/s^2, body rates Omega_B rad/s in B, gimbal rate rad/s)
leaves the UAV pipeline only through ``sanitize``: a non-finite command becomes the levelling-free
hover command ``[g, 0, 0, 0]`` with the gimbal still (and is counted), every component is clamped
to its limit (each clamp counted as an envelope violation), and the gimbal rate is limited so that
the gimbal angle does not leave its range within one control period (at or past a limit, no rate
further out). Pure functions, no state.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from common.config import GRAVITY_M_S2, VehicleConfig
from common.interfaces import Command
from common.mathutil import clamp


@dataclass(frozen=True)
class SetpointLimits:
    """thrust_min/max (m/s^2, mass-normalized), body_rate_max (rad/s, each axis), gimbal angle
    range (rad) and rate limit (rad/s), and the control period (s) the gimbal bound looks ahead."""

    thrust_min_m_s2: float
    thrust_max_m_s2: float
    body_rate_max_rad_s: float
    gimbal_angle_min: float
    gimbal_angle_max: float
    gimbal_rate_max_rad_s: float
    period_s: float

    @classmethod
    def from_vehicle(cls, vehicle: VehicleConfig, period_s: float) -> "SetpointLimits":
        q, g = vehicle.quadrotor, vehicle.gimbal
        return cls(0.0, q.thrust_max_m_s2, q.body_rate_max_rad_s, g.angle_min, g.angle_max, g.rate_max, period_s)


@dataclass(frozen=True)
class SanitizeResult:
    """The command as sent; ``nonfinite``: the input had a NaN/inf (replaced by hover);
    ``violations``: how many components were clamped (0 for a command inside the envelope)."""

    command: Command
    nonfinite: bool
    violations: int


def hover_command(status: str = "sanitized_hover") -> Command:
    """Level hover thrust, no body rates, gimbal still."""
    return Command(thrust_m_s2=GRAVITY_M_S2, omega_B=np.zeros(3), gimbal_rate=0.0, status=status)


def sanitize(cmd: Command, limits: SetpointLimits, gimbal_angle: float | None) -> SanitizeResult:
    """``cmd`` made finite and clamped to ``limits``; ``gimbal_angle`` (rad, the current estimate or
    feedback; None when unknown) bounds the gimbal rate so one period cannot leave the range."""
    omega = np.asarray(cmd.omega_B, dtype=float).reshape(-1)
    values = (cmd.thrust_m_s2, *omega.tolist(), cmd.gimbal_rate)
    if omega.shape != (3,) or not all(math.isfinite(v) for v in values):
        return SanitizeResult(hover_command(), True, 0)
    violations = 0

    def lim(v: float, lo: float, hi: float) -> float:
        nonlocal violations
        c = clamp(v, lo, hi)
        if c != v:
            violations += 1
        return c

    thrust = lim(float(cmd.thrust_m_s2), limits.thrust_min_m_s2, limits.thrust_max_m_s2)
    r = limits.body_rate_max_rad_s
    omega_c = np.array([lim(float(w), -r, r) for w in omega])
    lo, hi = -limits.gimbal_rate_max_rad_s, limits.gimbal_rate_max_rad_s
    if gimbal_angle is not None and math.isfinite(gimbal_angle) and limits.period_s > 0:
        # never further out than the range within one period (at or past a limit: no rate outwards)
        lo = max(lo, min((limits.gimbal_angle_min - gimbal_angle) / limits.period_s, 0.0))
        hi = min(hi, max((limits.gimbal_angle_max - gimbal_angle) / limits.period_s, 0.0))
    rate = lim(float(cmd.gimbal_rate), lo, hi)
    if not violations:
        return SanitizeResult(cmd, False, 0)
    return SanitizeResult(replace(cmd, thrust_m_s2=thrust, omega_B=omega_c, gimbal_rate=rate), False, violations)
