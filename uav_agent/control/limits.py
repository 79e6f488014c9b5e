"""The MPC's limits in SI units, from the method's MPCConfig and the vehicle (hard and soft).

Hard (QP bounds): thrust [thrust_min, thrust_max], body rates, gimbal rate and angle.
Soft (exact-penalty rows): image bounds u_max, v_max (px), depth z_min (m), the height floor (m)
and barrier rate (1/s), the envelope speed_max (m/s) and accel_max (m/s^2) in the world; the
acceleration as PX4 bounds it, horizontal and vertical apart: the horizontal by an octagon around
|a_xy| <= accel_max (facets at accel_h_facet = accel_max: at least accel_max in every direction,
at most accel_max / cos(pi / 8) in the octagon's corners), the vertical by |a_z| <= accel_v_max.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from common.config import GRAVITY_M_S2, VehicleConfig
from uav_agent.control.config import MPCConfig


@dataclass(frozen=True)
class Bounds:
    """Limits of one method's QP (units in the docstring of this module; angles rad)."""

    thrust_min: float
    thrust_max: float
    rate_max: float
    theta_min: float
    theta_max: float
    theta_dot_max: float
    u_max: float
    v_max: float
    z_min: float
    speed_max: float
    accel_max: float
    accel_v_max: float
    accel_h_facet: float
    height_floor: float
    barrier_rate: float


def mpc_bounds(cfg: MPCConfig, vehicle: VehicleConfig) -> Bounds:
    """Bounds of ``cfg``'s QP for ``vehicle``. Thrust: ``cfg.thrust_*_m_s2`` or, by default,
    [g - accel_max, thrust_to_weight * g] (the airframe's limit above: holding height while
    tilted needs more than g + accel_max; the envelope rows keep the acceleration in bounds)."""
    g = GRAVITY_M_S2
    quad = vehicle.quadrotor
    t_min = cfg.thrust_min_m_s2 if cfg.thrust_min_m_s2 is not None else g - quad.accel_max_m_s2
    t_max = cfg.thrust_max_m_s2 if cfg.thrust_max_m_s2 is not None else quad.thrust_max_m_s2
    if not 0.0 < t_min < g < t_max:
        raise ValueError(f"thrust bounds [{t_min}, {t_max}] m/s^2 must bracket hover {g}")
    if t_max > quad.thrust_max_m_s2 + 1e-9:
        raise ValueError(f"thrust_max_m_s2 {t_max} exceeds the airframe's {quad.thrust_max_m_s2:.2f} m/s^2")
    a_max = quad.accel_max_m_s2
    a_v = cfg.envelope_vertical_m_s2 if cfg.envelope_vertical_m_s2 is not None else a_max
    gim = vehicle.gimbal
    if cfg.gimbal == "fixed":
        th = math.radians(cfg.fixed_gimbal_angle_deg)
        th_min, th_max = th, th
    else:
        th_min, th_max = gim.angle_min, gim.angle_max
    return Bounds(
        thrust_min=t_min, thrust_max=t_max, rate_max=quad.body_rate_max_rad_s,
        theta_min=th_min, theta_max=th_max,
        theta_dot_max=gim.rate_max if cfg.gimbal == "mpc" else 0.0,
        u_max=vehicle.camera.u_max_px - cfg.fov_margin_px, v_max=vehicle.camera.v_max_px - cfg.fov_margin_px,
        z_min=vehicle.camera.z_min_m,
        speed_max=quad.speed_max_m_s, accel_max=a_max, accel_v_max=a_v,
        accel_h_facet=a_max,
        height_floor=cfg.height_floor_m, barrier_rate=cfg.height_barrier_rate,
    )
