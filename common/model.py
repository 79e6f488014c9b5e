"""The active-perception dynamics f_Psi(x, u) of the paper, written once in CasADi.

State x (13): p_B_in_N (3, m), v_B_in_N (3, m/s), q_N_B (4, wxyz), u_I, v_I (px, from the
principal point), gimbal_angle theta (rad).
Control u (5): T (mass-normalized collective thrust along +z_B, m/s^2), Omega_B (3, body rates in
B, rad/s), theta_dot (rad/s).
Parameters Psi (6) = target_motion = [a_N (3, m/s^2), Omega_N (3, rad/s)], both expressed in N.

Frames: N (UGV, z up), B (UAV body, FLU), C (camera, OpenCV: x right, y down, z optical axis).
The MPC, the estimator and the model-vs-plant tests all use this module.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from common.camera import project_point
from common.config import GRAVITY_M_S2, CameraConfig, GimbalConfig
from common.rotations import R_C_B as np_R_C_B
from common.rotations import quat_to_rot as np_quat_to_rot

NX = 13
NU = 5
NP = 6

# State layout.
IX_P = slice(0, 3)
IX_V = slice(3, 6)
IX_Q = slice(6, 10)
IX_UI = 10
IX_VI = 11
IX_THETA = 12
# Control layout.
IU_T = 0
IU_OMEGA = slice(1, 4)
IU_THETA_DOT = 4
# Parameter layout.
IP_A = slice(0, 3)
IP_OMEGA = slice(3, 6)

STATE_NAMES = ("px", "py", "pz", "vx", "vy", "vz", "qw", "qx", "qy", "qz", "u_I", "v_I", "theta")
CONTROL_NAMES = ("T", "wx", "wy", "wz", "theta_dot")


@dataclass(frozen=True)
class ModelParams:
    """Constants of f_Psi: focal lengths (px), camera centre in B (m), gravity (m/s^2)."""

    fx_px: float
    fy_px: float
    p_C_in_B: tuple[float, float, float]
    gravity: float = GRAVITY_M_S2

    @classmethod
    def from_config(cls, camera: CameraConfig, gimbal: GimbalConfig) -> "ModelParams":
        return cls(camera.fx_px, camera.fy_px, tuple(gimbal.p_C_in_B_m))


# ---------------------------------------------------------------- symbolic building blocks


def skew(w):
    return ca.vertcat(
        ca.horzcat(0, -w[2], w[1]),
        ca.horzcat(w[2], 0, -w[0]),
        ca.horzcat(-w[1], w[0], 0),
    )


def quat_to_rot(q):
    """Rotation matrix of a wxyz quaternion (symbolic)."""
    w, x, y, z = q[0], q[1], q[2], q[3]
    return ca.vertcat(
        ca.horzcat(1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)),
        ca.horzcat(2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)),
        ca.horzcat(2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)),
    )


def quat_mul(p, q):
    pw, px, py, pz = p[0], p[1], p[2], p[3]
    qw, qx, qy, qz = q[0], q[1], q[2], q[3]
    return ca.vertcat(
        pw * qw - px * qx - py * qy - pz * qz,
        pw * qx + px * qw + py * qz - pz * qy,
        pw * qy - px * qz + py * qw + pz * qx,
        pw * qz + px * qy - py * qx + pz * qw,
    )


def gimbal_rotation(theta):
    """^C_B R(theta), the paper's matrix."""
    c, s = ca.cos(theta), ca.sin(theta)
    return ca.vertcat(ca.horzcat(0, -1, 0), ca.horzcat(-c, 0, -s), ca.horzcat(s, 0, -c))


def target_in_camera(x, params: ModelParams):
    """^C p_N = -R_C_N p_B_in_N + ^C p_B (m)."""
    p = x[IX_P]
    R_N_B = quat_to_rot(x[IX_Q])
    R_C_B = gimbal_rotation(x[IX_THETA])
    R_C_N = R_C_B @ R_N_B.T
    p_B_in_C = -R_C_B @ ca.DM(params.p_C_in_B)
    return -R_C_N @ p + p_B_in_C


def target_in_camera_rate(x, u, psi, params: ModelParams):
    """d/dt ^C p_N, the paper's four terms (m/s)."""
    p, v = x[IX_P], x[IX_V]
    R_N_B = quat_to_rot(x[IX_Q])
    R_C_B = gimbal_rotation(x[IX_THETA])
    R_C_N = R_C_B @ R_N_B.T
    omega_B = u[IU_OMEGA]
    omega_N = psi[IP_OMEGA]
    w_CB_in_C = ca.vertcat(u[IU_THETA_DOT], 0, 0)
    p_B_in_C = -R_C_B @ ca.DM(params.p_C_in_B)
    return (
        (skew(w_CB_in_C) + skew(R_C_B @ omega_B)) @ R_C_N @ p
        - R_C_N @ skew(omega_N) @ p
        - R_C_N @ v
        - skew(w_CB_in_C) @ p_B_in_C
    )


def project(p_N_in_C, params: ModelParams):
    """Pinhole projection (u_I, v_I) in px from the principal point."""
    return ca.vertcat(
        params.fx_px * p_N_in_C[0] / p_N_in_C[2],
        params.fy_px * p_N_in_C[1] / p_N_in_C[2],
    )


def image_rate(p_N_in_C, p_N_in_C_dot, params: ModelParams):
    """The paper's compact form of the image-plane velocity (px/s)."""
    s = ca.cross(p_N_in_C_dot, p_N_in_C)
    K = ca.DM([[0, -params.fx_px, 0], [params.fy_px, 0, 0]])
    return (K @ s) / (p_N_in_C[2] ** 2)


def dynamics(x, u, psi, params: ModelParams):
    """Continuous-time f_Psi(x, u) -> x_dot (13,). The beta (angular acceleration) term is omitted."""
    p, v, q = x[IX_P], x[IX_V], x[IX_Q]
    a_N, omega_N = psi[IP_A], psi[IP_OMEGA]
    R_N_B = quat_to_rot(q)
    g_N = ca.DM([0.0, 0.0, -params.gravity])
    thrust_B = ca.vertcat(0, 0, u[IU_T])
    W = skew(omega_N)
    p_dot = v
    v_dot = -2 * W @ v - W @ W @ p + g_N + R_N_B @ thrust_B - a_N
    # R_N_B_dot = -[Omega_N]x R_N_B + R_N_B [Omega_B]x  <=>  q_dot = 1/2 (q ⊗ Omega_B - Omega_N ⊗ q)
    q_dot = 0.5 * (quat_mul(q, ca.vertcat(0, u[IU_OMEGA])) - quat_mul(ca.vertcat(0, omega_N), q))
    pc = target_in_camera(x, params)
    pc_dot = target_in_camera_rate(x, u, psi, params)
    uv_dot = image_rate(pc, pc_dot, params)
    return ca.vertcat(p_dot, v_dot, q_dot, uv_dot, u[IU_THETA_DOT])


def rk4_step(x, u, psi, dt: float, params: ModelParams, normalize_quaternion: bool = True):
    """One RK4 step of length dt (s) with u and psi held constant."""
    k1 = dynamics(x, u, psi, params)
    k2 = dynamics(x + dt / 2 * k1, u, psi, params)
    k3 = dynamics(x + dt / 2 * k2, u, psi, params)
    k4 = dynamics(x + dt * k3, u, psi, params)
    x_next = x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    if normalize_quaternion:
        q = x_next[IX_Q]
        x_next = ca.vertcat(x_next[IX_P], x_next[IX_V], q / ca.norm_2(q), x_next[IX_Q.stop :])
    return x_next


# ---------------------------------------------------------------- target motion


def target_motion_from_primitives(v_x: float, a_x: float, omega_z: float) -> np.ndarray:
    """Psi = [a_N, Omega_N] from the UGV primitives: a_N = [a_x, v_x w_z, 0], Omega_N = [0, 0, w_z]."""
    return np.array([a_x, v_x * omega_z, 0.0, 0.0, 0.0, omega_z])


def target_motion_sequence(v_x0: float, a_x: np.ndarray, omega_z: np.ndarray, dt: float) -> np.ndarray:
    """Psi_0..Psi_{H-1} (H, 6) from predicted a_x, omega_z (H,), v_x propagated from v_x0 by a_x."""
    a_x = np.asarray(a_x, dtype=float)
    omega_z = np.asarray(omega_z, dtype=float)
    v_x = ugv_speed_sequence(v_x0, a_x, dt)[:-1]
    out = np.zeros((a_x.shape[0], NP))
    out[:, 0] = a_x
    out[:, 1] = v_x * omega_z
    out[:, 5] = omega_z
    return out


def ugv_speed_sequence(v_x0: float, a_x: np.ndarray, dt: float) -> np.ndarray:
    """UGV forward speed v_x (m/s) at t + k dt, k = 0..H (H + 1,), from v_x0 and the predicted
    a_x (H,) held over each step: the v_x that ``target_motion_sequence`` puts in a_N,y."""
    a_x = np.asarray(a_x, dtype=float)
    return float(v_x0) + dt * np.concatenate([[0.0], np.cumsum(a_x)])


# ---------------------------------------------------------------- inertial motion of B (envelope)


def inertial_velocity(x, psi, v_x):
    """Velocity of B in an inertial frame, expressed in N (m/s, (3,)): the UGV's own velocity
    [v_x, 0, 0] plus Omega_N x p_B_in_N plus the relative v_B_in_N (v_x: UGV speed, m/s)."""
    p, v = x[IX_P], x[IX_V]
    return ca.vertcat(v_x, 0, 0) + ca.cross(psi[IP_OMEGA], p) + v


# ---------------------------------------------------------------- numeric functions


class ActivePerceptionModel:
    """CasADi Functions of f_Psi for one parameter set.

    ``f(x, u, psi)`` continuous dynamics; ``F(x, u, psi)`` RK4 step of ``dt``;
    ``F_jac(x, u, psi) -> (x_next, A, B)``; ``p_C_N(x)`` target in camera (m);
    ``image(x) -> (u_I, v_I)`` projection of the pose (px).
    """

    def __init__(self, params: ModelParams, dt: float):
        self.params = params
        self.dt = float(dt)
        x = ca.SX.sym("x", NX)
        u = ca.SX.sym("u", NU)
        psi = ca.SX.sym("psi", NP)
        self._x, self._u, self._psi = x, u, psi
        xdot = dynamics(x, u, psi, params)
        x_next = rk4_step(x, u, psi, self.dt, params)
        pc = target_in_camera(x, params)
        self.f = ca.Function("f", [x, u, psi], [xdot], ["x", "u", "psi"], ["xdot"])
        self.F = ca.Function("F", [x, u, psi], [x_next], ["x", "u", "psi"], ["x_next"])
        self.F_jac = ca.Function(
            "F_jac",
            [x, u, psi],
            [x_next, ca.jacobian(x_next, x), ca.jacobian(x_next, u)],
            ["x", "u", "psi"],
            ["x_next", "A", "B"],
        )
        self.p_C_N = ca.Function("p_C_N", [x], [pc], ["x"], ["p_C_N"])
        self.p_C_N_jac = ca.Function("p_C_N_jac", [x], [pc, ca.jacobian(pc, x)], ["x"], ["p_C_N", "J"])
        self.image = ca.Function("image", [x], [project(pc, params)], ["x"], ["uv"])
        self.image_rate = ca.Function(
            "image_rate",
            [x, u, psi],
            [image_rate(pc, target_in_camera_rate(x, u, psi, params), params)],
            ["x", "u", "psi"],
            ["uv_dot"],
        )

    def simulate(self, x0: np.ndarray, u_seq: np.ndarray, psi_seq: np.ndarray) -> np.ndarray:
        """Roll the RK4 model out: x0 (13,), u_seq (K, 5), psi_seq (K, 6) -> (K+1, 13)."""
        xs = np.zeros((u_seq.shape[0] + 1, NX))
        xs[0] = x0
        for k in range(u_seq.shape[0]):
            xs[k + 1] = np.asarray(self.F(xs[k], u_seq[k], psi_seq[k])).ravel()
        return xs


def consistent_image_state(x: np.ndarray, params: ModelParams) -> np.ndarray:
    """Copy of x (13,) with (u_I, v_I) set to the projection of its pose."""
    x = np.array(x, dtype=float)
    x[IX_UI], x[IX_VI] = project_point(target_in_camera_np(x, params), params.fx_px, params.fy_px)
    return x


def target_in_camera_np(x: np.ndarray, params: ModelParams) -> np.ndarray:
    """Numeric ^C p_N (3,) in m for a state x (13,); same equation as target_in_camera."""
    Rcb = np_R_C_B(float(x[IX_THETA]))
    return -Rcb @ np_quat_to_rot(x[IX_Q]).T @ x[IX_P] - Rcb @ np.asarray(params.p_C_in_B)
