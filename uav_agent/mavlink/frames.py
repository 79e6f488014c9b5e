"""PX4 NED/FRD <-> the project's frames (W z-up, B FLU), thrust and gimbal-angle mappings.

The only place in the project where NED/FRD appears (the simulator's MAVLink edge imports this
module too). Pure functions, numpy in and out; quaternions are Hamilton, scalar first (wxyz).

Frames
- W: world, z up, **ENU**: x East, y North, z Up (ROS REP-103, as MAVROS and Gazebo/PX4 SITL do).
  PX4's local frame is NED (x North, y East, z Down), same origin. ``R_NED_W`` swaps x/y and
  flips z; it is symmetric and its own inverse.
- B: body FLU (x forward, y left, z up). PX4's body frame is FRD; ``R_FRD_FLU = diag(1, -1, -1)``.
- Attitude: ``q_W_B = q_W_NED (x) q_NED_FRD (x) q_FRD_FLU``.

Thrust: PX4's SET_ATTITUDE_TARGET ``thrust`` is normalized collective thrust in [0, 1]; with the
hover-thrust parameter ``MPC_THR_HOVER`` (the normalized thrust that holds 1 g) and a linear thrust
curve, ``thrust_norm = MPC_THR_HOVER * T / g`` for a mass-normalized thrust T (m/s^2).

Gimbal: the paper's theta (``gimbal_angle``) is 0 with the optical axis along -z_B (down) and
positive toward +x_B: z_C in B = [sin theta, 0, -cos theta] (``common.rotations.R_C_B``). The
MAVLink gimbal pitch phi is 0 at the horizon (optical axis along +x_FRD) and positive nose-up
(the axis tilts toward -z_FRD = up): axis in FRD = [cos phi, 0, -sin phi], in FLU
[cos phi, 0, sin phi]. Equating, sin theta = cos phi and cos theta = -sin phi, so
**theta = phi + pi/2** (straight down: phi = -90 deg, theta = 0; horizon: theta = 90 deg).
GIMBAL_DEVICE_ATTITUDE_STATUS reports the gimbal's attitude in the protocol's "vehicle frame"
(earth frame rotated by the vehicle's yaw: level, x along the heading) unless it is in the earth
frame; turning that into the body-relative theta needs the vehicle's roll and pitch
(``gimbal_angle_from_device_q``).
"""

from __future__ import annotations

import math

import numpy as np

from common.config import GRAVITY_M_S2
from common.rotations import quat_mul, quat_to_rot, rot_to_quat

_S = math.sqrt(0.5)
R_NED_W = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])  # == R_W_NED
R_FRD_FLU = np.diag([1.0, -1.0, -1.0])  # == R_FLU_FRD
Q_W_NED = np.array([0.0, _S, _S, 0.0])  # pi about (x + y)/sqrt(2); its own inverse up to sign
Q_FRD_FLU = np.array([0.0, 1.0, 0.0, 0.0])  # pi about x
HALF_PI = 0.5 * math.pi


# ------------------------------------------------------------------ vectors


def ned_to_w(v_ned) -> np.ndarray:
    """A vector (3,) in NED (position m, velocity m/s, ...) in W (ENU)."""
    v = np.asarray(v_ned, dtype=float).reshape(3)
    return np.array([v[1], v[0], -v[2]])


def w_to_ned(v_w) -> np.ndarray:
    """A vector (3,) in W (ENU) in NED."""
    v = np.asarray(v_w, dtype=float).reshape(3)
    return np.array([v[1], v[0], -v[2]])


def frd_to_flu(v_frd) -> np.ndarray:
    """A body vector (3,) (rates rad/s, specific force m/s^2, ...) from FRD to FLU."""
    v = np.asarray(v_frd, dtype=float).reshape(3)
    return np.array([v[0], -v[1], -v[2]])


def flu_to_frd(v_flu) -> np.ndarray:
    """A body vector (3,) from FLU to FRD."""
    v = np.asarray(v_flu, dtype=float).reshape(3)
    return np.array([v[0], -v[1], -v[2]])


# ------------------------------------------------------------------ attitude


def _canonical(q: np.ndarray) -> np.ndarray:
    n = float(np.linalg.norm(q))
    if not math.isfinite(n) or n < 1e-9:
        raise ValueError(f"not a rotation quaternion: {q}")
    q = q / n
    return q if q[0] >= 0.0 else -q


def q_ned_frd_to_w_b(q_NED_FRD) -> np.ndarray:
    """PX4 attitude quaternion (wxyz, FRD body in NED) -> q_W_B (wxyz, FLU body in ENU world), w >= 0."""
    q = np.asarray(q_NED_FRD, dtype=float).reshape(4)
    return _canonical(quat_mul(quat_mul(Q_W_NED, _canonical(q)), Q_FRD_FLU))


def q_w_b_to_ned_frd(q_W_B) -> np.ndarray:
    """q_W_B (wxyz) -> PX4's q_NED_FRD (wxyz), w >= 0."""
    q = np.asarray(q_W_B, dtype=float).reshape(4)
    return _canonical(quat_mul(quat_mul(Q_W_NED, _canonical(q)), Q_FRD_FLU))  # both factors self-inverse


def euler_zyx_from_quat(q) -> tuple[float, float, float]:
    """(roll, pitch, yaw) rad, ZYX (aerospace) Euler angles of a wxyz quaternion (PX4's ATTITUDE)."""
    w, x, y, z = _canonical(np.asarray(q, dtype=float).reshape(4))
    roll = math.atan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
    pitch = math.asin(max(-1.0, min(1.0, 2.0 * (w * y - z * x))))
    yaw = math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    return roll, pitch, yaw


def quat_from_euler_zyx(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """wxyz quaternion of ZYX Euler angles (rad): R = Rz(yaw) Ry(pitch) Rx(roll)."""
    cr, sr = math.cos(0.5 * roll), math.sin(0.5 * roll)
    cp, sp = math.cos(0.5 * pitch), math.sin(0.5 * pitch)
    cy, sy = math.cos(0.5 * yaw), math.sin(0.5 * yaw)
    return _canonical(np.array([
        cr * cp * cy + sr * sp * sy,
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
    ]))


def yaw_ned_to_w(yaw_ned_rad: float) -> float:
    """Heading in NED (0 = North, positive clockwise seen from above) -> yaw of x_B in W (ENU:
    0 = East, positive counter-clockwise), wrapped to (-pi, pi]."""
    return _wrap(HALF_PI - float(yaw_ned_rad))


def yaw_w_to_ned(yaw_w_rad: float) -> float:
    """Yaw in W (ENU) -> heading in NED, wrapped to (-pi, pi]."""
    return _wrap(HALF_PI - float(yaw_w_rad))


def _wrap(a: float) -> float:
    a = math.fmod(a + math.pi, 2.0 * math.pi)
    return (a + 2.0 * math.pi if a <= 0.0 else a) - math.pi


# ------------------------------------------------------------------ thrust


def thrust_to_normalized(thrust_m_s2: float, hover_thrust_norm: float, g_m_s2: float = GRAVITY_M_S2) -> float:
    """Mass-normalized collective thrust T (m/s^2, along +z_B) -> PX4 normalized thrust in [0, 1]:
    ``MPC_THR_HOVER * T / g``, clipped. ``hover_thrust_norm`` in (0, 1]."""
    if not (0.0 < hover_thrust_norm <= 1.0):
        raise ValueError(f"hover thrust must be in (0, 1], got {hover_thrust_norm}")
    t = hover_thrust_norm * float(thrust_m_s2) / g_m_s2
    if not math.isfinite(t):
        raise ValueError(f"non-finite thrust {thrust_m_s2}")
    return min(1.0, max(0.0, t))


def normalized_to_thrust(thrust_norm: float, hover_thrust_norm: float, g_m_s2: float = GRAVITY_M_S2) -> float:
    """PX4 normalized thrust (clipped to [0, 1]) -> mass-normalized thrust (m/s^2): ``t g / hover``."""
    if not (0.0 < hover_thrust_norm <= 1.0):
        raise ValueError(f"hover thrust must be in (0, 1], got {hover_thrust_norm}")
    t = float(thrust_norm)
    if not math.isfinite(t):
        raise ValueError(f"non-finite normalized thrust {thrust_norm}")
    return min(1.0, max(0.0, t)) * g_m_s2 / hover_thrust_norm


# ------------------------------------------------------------------ gimbal


def gimbal_angle_from_pitch(pitch_rad: float) -> float:
    """MAVLink gimbal pitch phi relative to the body (0 = forward, negative down) -> theta (rad)."""
    return float(pitch_rad) + HALF_PI


def pitch_from_gimbal_angle(gimbal_angle_rad: float) -> float:
    """theta (rad; 0 = down along -z_B) -> MAVLink gimbal pitch phi relative to the body (rad)."""
    return float(gimbal_angle_rad) - HALF_PI


def _rot_y(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def _rot_z(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _R_V_FRD(q_W_B) -> np.ndarray:
    """Body FRD in the gimbal protocol's vehicle frame V (NED rotated by the vehicle's yaw)."""
    q_ned = q_w_b_to_ned_frd(q_W_B)
    _, _, yaw = euler_zyx_from_quat(q_ned)
    return _rot_z(yaw).T @ quat_to_rot(q_ned)


def gimbal_angle_from_device_q(q_V_G, q_W_B) -> float:
    """theta (rad) of a pitch gimbal from GIMBAL_DEVICE_ATTITUDE_STATUS's quaternion q_V_G (wxyz,
    the camera frame G, x along the optical axis, in the vehicle frame V) and the vehicle's
    attitude q_W_B (wxyz): the optical axis in B gives theta = atan2(d_x, -d_z)."""
    R_V_G = quat_to_rot(_canonical(np.asarray(q_V_G, dtype=float).reshape(4)))
    d_frd = _R_V_FRD(q_W_B).T @ R_V_G[:, 0]
    d = frd_to_flu(d_frd)
    return math.atan2(d[0], -d[2])


def device_q_from_gimbal_angle(gimbal_angle_rad: float, q_W_B) -> np.ndarray:
    """The inverse, for a simulated gimbal fixed to the body: q_V_G (wxyz) of a camera pitched by
    phi = theta - pi/2 about the body's y axis (FRD), seen from the vehicle frame."""
    R_FRD_G = _rot_y(pitch_from_gimbal_angle(gimbal_angle_rad))
    return rot_to_quat(_R_V_FRD(q_W_B) @ R_FRD_G)


def gimbal_q_earth_to_vehicle(q_E_G, delta_yaw_rad: float) -> np.ndarray:
    """A gimbal quaternion reported in the earth frame (NED) -> the vehicle frame V:
    q_V_G = q_yaw(delta_yaw)^-1 (x) q_E_G (MAVLink: q_earth = q_delta_yaw * q_vehicle)."""
    h = 0.5 * float(delta_yaw_rad)
    q_inv = np.array([math.cos(h), 0.0, 0.0, -math.sin(h)])
    return _canonical(quat_mul(q_inv, _canonical(np.asarray(q_E_G, dtype=float).reshape(4))))
