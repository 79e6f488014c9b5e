"""What the renderer needs to know about the world at one capture, and how to get it from the
simulator's truth.

Frames: W world (z up, the ground is its plane z = 0), N the UGV (z up, origin on the ground,
x_N forward; the bundle lies in N's plane z = 0 centred on N's origin), B the UAV body (FLU),
C the camera (OpenCV: x right, y down, z along the optical axis). R_X_Y maps Y-coordinates to
X-coordinates; quaternions are wxyz. The camera's optical centre is fixed in B at
``p_C_in_B`` (``VehicleConfig.gimbal.p_C_in_B_m``, on the gimbal axis); its orientation is the
paper's R_C_B(theta) (``common.rotations.R_C_B``), theta the gimbal angle (0: straight down).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from common.mathutil import cross3, norm
from common.rotations import R_C_B, quat_to_rot


def _vec3(name: str, v) -> np.ndarray:
    a = np.asarray(v, dtype=float).reshape(-1)
    if a.shape != (3,) or not np.isfinite(a).all():
        raise ValueError(f"{name} must be a finite 3-vector, got {v!r}")
    return a


@dataclass(frozen=True)
class RenderWorld:
    """One capture (the pose at mid-exposure).

    t_s: capture time (s; drives the exposure process). R_W_C (3, 3), p_C_in_W (3,) m: camera
    pose in W. p_N_in_W (3,) m (z = 0), yaw_N_rad: UGV pose in W. For motion blur:
    v_C_in_W (3,) m/s and omega_C_in_C (3,) rad/s the camera's velocity in W and angular
    velocity in C; v_N_in_W (3,) m/s and omega_N_z_rad_s the UGV's velocity and yaw rate.
    exposure_s: shutter time (s); None takes ``RenderConfig.exposure.exposure_time_s``.
    """

    t_s: float
    R_W_C: np.ndarray
    p_C_in_W: np.ndarray
    p_N_in_W: np.ndarray
    yaw_N_rad: float
    v_C_in_W: np.ndarray = field(default_factory=lambda: np.zeros(3))
    omega_C_in_C: np.ndarray = field(default_factory=lambda: np.zeros(3))
    v_N_in_W: np.ndarray = field(default_factory=lambda: np.zeros(3))
    omega_N_z_rad_s: float = 0.0
    exposure_s: float | None = None

    def __post_init__(self):
        R = np.asarray(self.R_W_C, dtype=float)
        if R.shape != (3, 3) or not np.all(np.isfinite(R)) or not np.allclose(R.T @ R, np.eye(3), atol=1e-6):
            raise ValueError("R_W_C must be a finite rotation matrix (3, 3)")
        object.__setattr__(self, "R_W_C", R)
        for name in ("p_C_in_W", "p_N_in_W", "v_C_in_W", "omega_C_in_C", "v_N_in_W"):
            object.__setattr__(self, name, _vec3(name, getattr(self, name)))
        for name in ("t_s", "yaw_N_rad", "omega_N_z_rad_s"):
            if not math.isfinite(float(getattr(self, name))):
                raise ValueError(f"{name} must be finite")
        if self.exposure_s is not None and not (math.isfinite(self.exposure_s) and 0.0 <= self.exposure_s <= 1.0):
            raise ValueError(f"exposure_s must be in [0, 1] s, got {self.exposure_s}")


def camera_pose_in_W(p_B_in_W, q_W_B, gimbal_angle_rad: float, p_C_in_B) -> tuple[np.ndarray, np.ndarray]:
    """(R_W_C (3, 3), p_C_in_W (3,) m) of the camera from the UAV's pose (q_W_B wxyz) and the
    gimbal angle (rad): R_W_C = R_W_B R_C_B(theta)^T, p_C_in_W = p_B_in_W + R_W_B p_C_in_B."""
    q = np.asarray(q_W_B, dtype=float)
    R_W_B = quat_to_rot(q / norm(q))
    R_W_C = R_W_B @ R_C_B(float(gimbal_angle_rad)).T
    return R_W_C, np.asarray(p_B_in_W, dtype=float) + R_W_B @ np.asarray(p_C_in_B, dtype=float)


def camera_velocity(v_B_in_W, omega_B, q_W_B, gimbal_angle_rad: float, gimbal_rate_rad_s: float, p_C_in_B):
    """(v_C_in_W (3,) m/s, omega_C_in_C (3,) rad/s) of the camera from the UAV's velocity in W,
    its body rates omega_B (in B, rad/s) and the gimbal rate (rad/s). The gimbal turns C about
    its own x axis: omega_C = R_C_B(theta) omega_B + [theta_dot, 0, 0]."""
    q = np.asarray(q_W_B, dtype=float)
    R_W_B = quat_to_rot(q / norm(q))
    w = np.asarray(omega_B, dtype=float)
    v_C = np.asarray(v_B_in_W, dtype=float) + R_W_B @ cross3(w, np.asarray(p_C_in_B, dtype=float))
    omega_C = R_C_B(float(gimbal_angle_rad)) @ w + np.array([float(gimbal_rate_rad_s), 0.0, 0.0])
    return v_C, omega_C


def world_from_truth(
    t_s: float,
    p_B_in_W,
    v_B_in_W,
    q_W_B,
    omega_B,
    gimbal_angle_rad: float,
    gimbal_rate_rad_s: float,
    p_C_in_B,
    p_N_in_W,
    yaw_N_rad: float,
    v_N_in_W=(0.0, 0.0, 0.0),
    omega_N_z_rad_s: float = 0.0,
    exposure_s: float | None = None,
) -> RenderWorld:
    """The RenderWorld of the simulator's truth: the UAV (``QuadrotorState``: p_B_in_W,
    v_B_in_W, q_W_B, omega_B), the gimbal servo (angle, rate), the UGV (``UGVState``:
    p_N_in_W, yaw_rad, v_N_in_W, omega_z) and p_C_in_B from the vehicle config."""
    R_W_C, p_C = camera_pose_in_W(p_B_in_W, q_W_B, gimbal_angle_rad, p_C_in_B)
    v_C, w_C = camera_velocity(v_B_in_W, omega_B, q_W_B, gimbal_angle_rad, gimbal_rate_rad_s, p_C_in_B)
    return RenderWorld(
        t_s=float(t_s),
        R_W_C=R_W_C,
        p_C_in_W=p_C,
        p_N_in_W=np.asarray(p_N_in_W, dtype=float),
        yaw_N_rad=float(yaw_N_rad),
        v_C_in_W=v_C,
        omega_C_in_C=w_C,
        v_N_in_W=np.asarray(v_N_in_W, dtype=float),
        omega_N_z_rad_s=float(omega_N_z_rad_s),
        exposure_s=exposure_s,
    )
