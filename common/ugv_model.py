"""THE UGV's speed and yaw-rate response (``UGVConfig``): the plant (``sim.ugv.UGVPlant``) steps it
and the predictor evaluation's held-command reference forecast runs it; pure functions that take
floats or numpy arrays (elementwise).

Over a step of dt (s) with a held command (v_cmd m/s, w_cmd rad/s):

    v' = v_cmd + (v - v_cmd) exp(-dt / tau_v),   then |v' - v| <= a_max dt          (speed)
    w' = w_cmd + (w - w_cmd) exp(-dt / tau_w),   then |w'| <= min(w_max, a_lat / |v'|)  (grip)

a_lat, the grip limit on the lateral acceleration |v omega| (m/s^2), is a_max unless the caller
gives another (``lateral_accel_max_m_s2``; ``math.inf``: no grip limit, |w'| <= w_max only).
"""

from __future__ import annotations

import math

import numpy as np

from common.config import UGVConfig


def _clip(x, lo, hi):
    """np.clip for arrays; min/max for floats (the plant steps this twice per control period, and
    numpy on scalars costs ~4x the whole step)."""
    if isinstance(x, np.ndarray) or isinstance(lo, np.ndarray):
        return np.clip(x, lo, hi)
    return min(max(x, lo), hi)


def yaw_rate_limit(cfg: UGVConfig, v_x, lateral_accel_max_m_s2: float | None = None):
    """Largest |omega_z| (rad/s) at speed v_x (m/s): min(yaw_rate_max, a_lat / |v_x|), a_lat =
    ``lateral_accel_max_m_s2`` (m/s^2; None: cfg.accel_max_m_s2; math.inf: yaw_rate_max at any speed)."""
    a_lat = cfg.accel_max_m_s2 if lateral_accel_max_m_s2 is None else lateral_accel_max_m_s2
    speed = abs(v_x)
    if isinstance(speed, np.ndarray):
        return np.where(speed * cfg.yaw_rate_max_rad_s <= a_lat, cfg.yaw_rate_max_rad_s,
                        a_lat / np.maximum(speed, 1e-12))
    if speed * cfg.yaw_rate_max_rad_s <= a_lat:
        return cfg.yaw_rate_max_rad_s
    return a_lat / speed


def speed_yaw_rate_step(cfg: UGVConfig, v_x, omega_z, v_cmd, w_cmd, dt_s: float,
                        lateral_accel_max_m_s2: float | None = None):
    """(v_x, omega_z) after dt_s (s) under the held command (module docstring; the grip limit as
    ``yaw_rate_limit``); floats in, floats out, arrays in, arrays out."""
    v_target = v_cmd + (v_x - v_cmd) * math.exp(-dt_s / cfg.speed_time_constant_s)
    dv_max = cfg.accel_max_m_s2 * dt_s
    v_new = v_x + _clip(v_target - v_x, -dv_max, dv_max)
    w_new = w_cmd + (omega_z - w_cmd) * math.exp(-dt_s / cfg.yaw_rate_time_constant_s)
    lim = yaw_rate_limit(cfg, v_new, lateral_accel_max_m_s2)
    return v_new, _clip(w_new, -lim, lim)
