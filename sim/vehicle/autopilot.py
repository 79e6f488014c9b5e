"""The simulated vehicle flying itself: a navigator for PX4's auto modes and a small cascaded
controller producing the plant's input (mass-normalized thrust T m/s^2, body rates Omega_B FLU).

Frames: W z-up (ENU), B FLU, quaternions wxyz. Not PX4's controllers, just a steady stand-in:
position P -> velocity PI -> acceleration (tilt-limited) -> thrust vector -> attitude P (Lee's
SO(3) error) -> body rates, saturated by the plant's envelope.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from common.config import GRAVITY_M_S2, QuadrotorConfig
from common.rotations import quat_to_rot
from sim.vehicle.config import AutopilotGainsConfig
from uav_agent.mavlink import px4

E_Z = np.array([0.0, 0.0, 1.0])


@dataclass
class Target:
    """What the position controller tracks. p_W (3,) m with NaN for axes flown by velocity only;
    v_ff_W (3,) m/s feed-forward (the velocity setpoint where p is NaN); yaw_rad; limits (m/s)."""

    p_W: np.ndarray
    v_ff_W: np.ndarray
    yaw_rad: float
    v_xy_max: float
    v_up_max: float
    v_down_max: float


def yaw_of(q_W_B: np.ndarray) -> float:
    """Heading of x_B in W (rad)."""
    R = quat_to_rot(q_W_B)
    return math.atan2(R[1, 0], R[0, 0])


class PositionController:
    """Cascaded controller (module docstring); ``control`` returns (T m/s^2, Omega_B (3,) rad/s)."""

    def __init__(self, gains: AutopilotGainsConfig, quad: QuadrotorConfig, tilt_max_deg: float):
        self.g = gains
        self.quad = quad
        self.tilt_max = math.radians(tilt_max_deg)
        self.integral = np.zeros(3)

    def reset(self) -> None:
        self.integral[:] = 0.0

    def control(self, p: np.ndarray, v: np.ndarray, q_W_B: np.ndarray, target: Target, dt: float,
                integrate: bool = True) -> tuple[float, np.ndarray]:
        g = self.g
        v_sp = np.array(target.v_ff_W, dtype=float)
        have_p = np.isfinite(target.p_W)
        v_sp[have_p] += g.position_gain_per_s * (target.p_W[have_p] - p[have_p])
        vxy = math.hypot(v_sp[0], v_sp[1])
        if vxy > target.v_xy_max:
            v_sp[:2] *= target.v_xy_max / vxy
        v_sp[2] = min(target.v_up_max, max(-target.v_down_max, v_sp[2]))
        e_v = v_sp - v
        if integrate:
            self.integral += g.velocity_integral_per_s2 * e_v * dt
            n = float(np.linalg.norm(self.integral))
            if n > g.integral_limit_m_s2:
                self.integral *= g.integral_limit_m_s2 / n
        a_sp = g.velocity_gain_per_s * e_v + self.integral
        a_xy_max = GRAVITY_M_S2 * math.tan(self.tilt_max)
        axy = math.hypot(a_sp[0], a_sp[1])
        if axy > a_xy_max:
            a_sp[:2] *= a_xy_max / axy
        f = a_sp + GRAVITY_M_S2 * E_Z
        f[2] = max(f[2], 0.3 * GRAVITY_M_S2)
        return self.thrust_and_rates(q_W_B, f, target.yaw_rad)

    def thrust_and_rates(self, q_W_B: np.ndarray, f_W: np.ndarray, yaw_rad: float) -> tuple[float, np.ndarray]:
        """Desired specific-force vector f_W (m/s^2) and heading -> (T along the current z_B, Omega_B)."""
        R = quat_to_rot(q_W_B)
        z_des = f_W / np.linalg.norm(f_W)
        x_c = np.array([math.cos(yaw_rad), math.sin(yaw_rad), 0.0])
        y_des = np.cross(z_des, x_c)
        y_des /= np.linalg.norm(y_des)
        x_des = np.cross(y_des, z_des)
        R_des = np.column_stack([x_des, y_des, z_des])
        T = min(self.quad.thrust_max_m_s2, max(0.0, float(f_W @ R[:, 2])))
        return T, self.attitude_rates(R, R_des)

    def attitude_rates(self, R: np.ndarray, R_des: np.ndarray) -> np.ndarray:
        """Body rates (FLU, rad/s) turning R toward R_des: -K e_R, e_R = vee(R_d^T R - R^T R_d) / 2."""
        E = R_des.T @ R - R.T @ R_des
        e_R = 0.5 * np.array([E[2, 1], E[0, 2], E[1, 0]])
        k = np.array([self.g.attitude_gain_per_s, self.g.attitude_gain_per_s, self.g.yaw_gain_per_s])
        w_max = self.quad.body_rate_max_rad_s
        return np.clip(-k * e_R, -w_max, w_max)


class Navigator:
    """Targets of PX4's auto modes (hold, takeoff, land, RTL) and of position/velocity offboard
    setpoints, from the vehicle state and its parameters (``param(name)``)."""

    def __init__(self, param, ground_z_m: float):
        self.param = param
        self.ground_z = ground_z_m
        self.mode: px4.Px4Mode | None = None
        self.hold_p = np.zeros(3)
        self.hold_yaw = 0.0
        self.takeoff_z = ground_z_m
        self.takeoff_done = False
        self.home_p = np.zeros(3)
        self.rtl_landing = False
        self.takeoff_alt_override_m: float | None = None  # height above home from the command's param7

    def set_home(self, p_W: np.ndarray) -> None:
        self.home_p = np.array(p_W, dtype=float)

    def enter(self, mode: px4.Px4Mode, p: np.ndarray, q_W_B: np.ndarray) -> None:
        """Capture the hold point / takeoff altitude when the flown mode changes."""
        prev, self.mode = self.mode, mode
        self.hold_p = np.array(p, dtype=float)
        self.hold_yaw = yaw_of(q_W_B)
        self.rtl_landing = False
        if prev == px4.AUTO_TAKEOFF and self.takeoff_done:
            self.hold_p[2] = self.takeoff_z  # PX4 loiters at the takeoff altitude
        if mode == px4.AUTO_TAKEOFF:
            h = self.takeoff_alt_override_m
            if h is None:
                h = float(self.param("MIS_TAKEOFF_ALT"))
            self.takeoff_z = self.home_p[2] + h
            self.takeoff_done = False

    def _limits(self) -> tuple[float, float, float]:
        return (float(self.param("MPC_XY_VEL_MAX")), float(self.param("MPC_Z_VEL_MAX_UP")),
                float(self.param("MPC_Z_VEL_MAX_DN")))

    def target(self, mode: px4.Px4Mode, p: np.ndarray) -> Target:
        vxy, vup, vdn = self._limits()
        zero = np.zeros(3)
        if mode == px4.AUTO_TAKEOFF:
            tgt = np.array([self.hold_p[0], self.hold_p[1], self.takeoff_z])
            if abs(p[2] - self.takeoff_z) < float(self.param("NAV_ACC_RAD")):
                self.takeoff_done = True
            return Target(tgt, zero, self.hold_yaw, vxy, float(self.param("MPC_TKO_SPEED")), vdn)
        if mode == px4.AUTO_LAND or (mode == px4.AUTO_RTL and self.rtl_landing):
            v_land = float(self.param("MPC_LAND_SPEED"))
            return Target(np.array([self.hold_p[0], self.hold_p[1], math.nan]), np.array([0.0, 0.0, -v_land]),
                          self.hold_yaw, vxy, vup, v_land)
        if mode == px4.AUTO_RTL:
            tgt = np.array([self.home_p[0], self.home_p[1], self.hold_p[2]])
            if math.hypot(*(p[:2] - tgt[:2])) < float(self.param("NAV_ACC_RAD")):
                self.rtl_landing = True
                self.hold_p = np.array(p, dtype=float)
            return Target(tgt, zero, self.hold_yaw, vxy, vup, vdn)
        # AUTO.LOITER, POSCTL / ALTCTL with centred sticks: hold the point captured at entry
        return Target(self.hold_p.copy(), zero, self.hold_yaw, vxy, vup, vdn)
