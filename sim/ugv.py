"""The UGV plant: differential drive on flat ground, and its wheel encoders.

Frames: W world (z up), N the UGV (x forward, z up, origin = the target, on the ground z = 0).
The UGV follows speed and yaw-rate commands through first-order responses
(``UGVConfig.speed_time_constant_s``, ``yaw_rate_time_constant_s``) within its envelope:
|v_x| <= speed_max, |dv_x/dt| <= accel_max, |omega_z| <= yaw_rate_max and, by default, a grip
limit on the lateral acceleration |v_x * omega_z| <= accel_max (enforced by limiting the yaw rate:
0.3 rad/s at 10 m/s). The grip limit is not in the paper: a scenario sets it
(``ugv_motion.lateral_accel_limit_m_s2``: a number, or null for none).

Used by ``sim.closed_loop`` and by the Zenoh runtime's simulated UGV node.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np

from common.config import UGVConfig
from common.mathutil import clamp
from common.ugv_model import speed_yaw_rate_step, yaw_rate_limit
from sim.config import EncoderNoiseConfig


@dataclass
class UGVState:
    """Truth of the UGV at time t_s.

    p_N_in_W (3,) m, on the ground (z = 0); yaw_rad heading of x_N in W; v_x (m/s) forward speed;
    a_x (m/s^2) = dv_x/dt over the last step; omega_z (rad/s) yaw rate.
    """

    t_s: float
    p_N_in_W: np.ndarray
    yaw_rad: float
    v_x: float
    a_x: float
    omega_z: float

    def copy(self) -> "UGVState":
        return replace(self, p_N_in_W=np.array(self.p_N_in_W, dtype=float))

    @property
    def v_N_in_W(self) -> np.ndarray:
        """Velocity of N's origin in W (3,), m/s."""
        return np.array([self.v_x * math.cos(self.yaw_rad), self.v_x * math.sin(self.yaw_rad), 0.0])


def wheel_speeds(cfg: UGVConfig, v_x: float, omega_z: float) -> tuple[float, float]:
    """Left and right wheel ground speeds (m/s): v_x -/+ omega_z * track / 2."""
    half = 0.5 * cfg.track_width_m
    return v_x - omega_z * half, v_x + omega_z * half


GRIP_FROM_CONFIG = "config"  # UGVPlant's default grip limit: UGVConfig.accel_max_m_s2


class UGVPlant:
    """Differential-drive UGV on flat ground.

    ``set_command(speed, yaw_rate)`` holds a command (clipped to the envelope);
    ``step(dt)`` advances the truth ``state`` by dt seconds and returns it.
    ``lateral_accel_limit_m_s2``: the grip limit on |v_x omega_z| (m/s^2); None: no grip limit
    (|omega_z| <= yaw_rate_max at any speed); default: ``cfg.accel_max_m_s2``.
    """

    def __init__(
        self,
        cfg: UGVConfig,
        p0_in_W: tuple[float, float] | np.ndarray = (0.0, 0.0),
        yaw0_rad: float = 0.0,
        v0_m_s: float = 0.0,
        omega0_rad_s: float = 0.0,
        lateral_accel_limit_m_s2: float | None | str = GRIP_FROM_CONFIG,
    ):
        self.cfg = cfg
        if lateral_accel_limit_m_s2 == GRIP_FROM_CONFIG:
            lateral_accel_limit_m_s2 = cfg.accel_max_m_s2
        if lateral_accel_limit_m_s2 is not None and not (
                isinstance(lateral_accel_limit_m_s2, (int, float)) and 0.0 < lateral_accel_limit_m_s2 < math.inf):
            raise ValueError(f"lateral_accel_limit_m_s2 must be a positive finite number or None, "
                             f"got {lateral_accel_limit_m_s2!r}")
        self.lateral_accel_limit_m_s2 = lateral_accel_limit_m_s2
        self._a_lat = math.inf if lateral_accel_limit_m_s2 is None else float(lateral_accel_limit_m_s2)
        p0 = np.asarray(p0_in_W, dtype=float).ravel()
        if p0.shape[0] not in (2, 3):
            raise ValueError(f"p0_in_W must have 2 or 3 elements, got {p0.shape}")
        v0 = clamp(float(v0_m_s), -cfg.speed_max_m_s, cfg.speed_max_m_s)
        lim = yaw_rate_limit(cfg, v0, self._a_lat)
        self.state = UGVState(
            t_s=0.0,
            p_N_in_W=np.array([p0[0], p0[1], 0.0]),
            yaw_rad=float(yaw0_rad),
            v_x=v0,
            a_x=0.0,
            omega_z=clamp(float(omega0_rad_s), -lim, lim),
        )
        self._speed_cmd = v0
        self._yaw_rate_cmd = self.state.omega_z

    @property
    def command(self) -> tuple[float, float]:
        """The held (speed m/s, yaw rate rad/s) command after clipping to the envelope."""
        return self._speed_cmd, self._yaw_rate_cmd

    def set_command(self, speed_m_s: float, yaw_rate_rad_s: float) -> None:
        """Hold a speed (m/s) and yaw-rate (rad/s) command; clipped to speed_max and yaw_rate_max."""
        if not (math.isfinite(speed_m_s) and math.isfinite(yaw_rate_rad_s)):
            raise ValueError(f"non-finite UGV command ({speed_m_s}, {yaw_rate_rad_s})")
        c = self.cfg
        self._speed_cmd = clamp(float(speed_m_s), -c.speed_max_m_s, c.speed_max_m_s)
        self._yaw_rate_cmd = clamp(float(yaw_rate_rad_s), -c.yaw_rate_max_rad_s, c.yaw_rate_max_rad_s)

    def step(self, dt_s: float) -> UGVState:
        """Advance by dt_s (s): exact first-order responses, then the acceleration limits; the
        pose is integrated along the arc with the mean speed and yaw rate of the step."""
        if dt_s <= 0.0:
            raise ValueError(f"dt_s must be positive, got {dt_s}")
        s = self.state
        v_new, w_new = speed_yaw_rate_step(self.cfg, s.v_x, s.omega_z, self._speed_cmd, self._yaw_rate_cmd, dt_s,
                                           self._a_lat)
        # pose along the arc (exact for constant mean speed and yaw rate over the step)
        v_m, w_m = 0.5 * (s.v_x + v_new), 0.5 * (s.omega_z + w_new)
        dyaw = w_m * dt_s
        if abs(dyaw) > 1e-9:
            dx = v_m / w_m * (math.sin(s.yaw_rad + dyaw) - math.sin(s.yaw_rad))
            dy = -v_m / w_m * (math.cos(s.yaw_rad + dyaw) - math.cos(s.yaw_rad))
        else:
            ym = s.yaw_rad + 0.5 * dyaw
            dx, dy = v_m * dt_s * math.cos(ym), v_m * dt_s * math.sin(ym)
        self.state = UGVState(
            t_s=s.t_s + dt_s,
            p_N_in_W=np.array([s.p_N_in_W[0] + dx, s.p_N_in_W[1] + dy, 0.0]),
            yaw_rad=math.remainder(s.yaw_rad + dyaw, 2.0 * math.pi),
            v_x=v_new,
            a_x=(v_new - s.v_x) / dt_s,
            omega_z=w_new,
        )
        return self.state


@dataclass(frozen=True)
class EncoderReading:
    """Cumulative wheel-encoder counts at stamp_s (s)."""

    stamp_s: float
    left_ticks: int
    right_ticks: int


@dataclass
class _WheelTrack:
    angle_rad: float = 0.0
    speed_m_s: float | None = field(default=None)


class WheelEncoders:
    """Quadrature encoders on the two drive wheels.

    ``read(state, dt)`` integrates each wheel angle over the dt (s) since the last read
    (trapezoid between the previous and the current wheel speeds), multiplies each increment by
    (1 + slip noise) (accumulates), quantizes to ``UGVConfig.encoder_ticks_per_rev`` and adds a
    per-read tick jitter (does not accumulate). Positive ticks = forward wheel rotation.
    """

    def __init__(self, cfg: UGVConfig, noise: EncoderNoiseConfig, rng: np.random.Generator):
        self.cfg = cfg
        self.noise = noise
        self.rng = rng
        self._left = _WheelTrack()
        self._right = _WheelTrack()

    @property
    def rad_per_tick(self) -> float:
        return 2.0 * math.pi / self.cfg.encoder_ticks_per_rev

    def _advance(self, track: _WheelTrack, speed: float, dt_s: float) -> int:
        prev = speed if track.speed_m_s is None else track.speed_m_s
        d_angle = 0.5 * (prev + speed) * dt_s / self.cfg.wheel_radius_m
        if self.noise.slip_sigma > 0.0:
            d_angle *= 1.0 + self.noise.slip_sigma * self.rng.standard_normal()
        track.angle_rad += d_angle
        track.speed_m_s = speed
        ticks = math.floor(track.angle_rad / self.rad_per_tick)
        if self.noise.tick_jitter_sigma > 0.0:
            ticks += int(round(self.noise.tick_jitter_sigma * self.rng.standard_normal()))
        return ticks

    def read(self, state: UGVState, dt_s: float) -> EncoderReading:
        """Counts after dt_s (s) more of motion ending in ``state`` (the UGV truth now)."""
        if dt_s < 0.0:
            raise ValueError(f"dt_s must be non-negative, got {dt_s}")
        v_l, v_r = wheel_speeds(self.cfg, state.v_x, state.omega_z)
        return EncoderReading(
            stamp_s=state.t_s,
            left_ticks=self._advance(self._left, v_l, dt_s),
            right_ticks=self._advance(self._right, v_r, dt_s),
        )
