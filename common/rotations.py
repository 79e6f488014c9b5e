"""Rotations in numpy. Quaternions are Hamilton, scalar first: ``q = [w, x, y, z]`` (wxyz).

``R_X_Y`` maps Y-coordinates to X-coordinates. ``quat_to_rot(q_X_Y) == R_X_Y``.
"""

from __future__ import annotations

import numpy as np


def skew(w: np.ndarray) -> np.ndarray:
    """[w]x such that skew(w) @ v == cross(w, v). w: (3,)."""
    return np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])


def quat_mul(p: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Hamilton product p ⊗ q, both wxyz (4,)."""
    pw, px, py, pz = p
    qw, qx, qy, qz = q
    return np.array(
        [
            pw * qw - px * qx - py * qy - pz * qz,
            pw * qx + px * qw + py * qz - pz * qy,
            pw * qy - px * qz + py * qw + pz * qx,
            pw * qz + px * qy - py * qx + pz * qw,
        ]
    )


def quat_conj(q: np.ndarray) -> np.ndarray:
    return np.array([q[0], -q[1], -q[2], -q[3]])


def quat_normalize(q: np.ndarray) -> np.ndarray:
    n = np.linalg.norm(q)
    if not np.isfinite(n) or n < 1e-12:
        raise ValueError(f"cannot normalize quaternion {q}")
    return q / n


def quat_to_rot(q: np.ndarray) -> np.ndarray:
    """Rotation matrix (3, 3) of a unit quaternion wxyz."""
    w, x, y, z = q
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def rot_to_quat(R: np.ndarray) -> np.ndarray:
    """Unit quaternion wxyz (w >= 0) of a rotation matrix (3, 3) (Shepperd's method)."""
    tr = np.trace(R)
    if tr > 0:
        s = 2.0 * np.sqrt(tr + 1.0)
        q = np.array([0.25 * s, (R[2, 1] - R[1, 2]) / s, (R[0, 2] - R[2, 0]) / s, (R[1, 0] - R[0, 1]) / s])
    elif R[0, 0] > R[1, 1] and R[0, 0] > R[2, 2]:
        s = 2.0 * np.sqrt(1.0 + R[0, 0] - R[1, 1] - R[2, 2])
        q = np.array([(R[2, 1] - R[1, 2]) / s, 0.25 * s, (R[0, 1] + R[1, 0]) / s, (R[0, 2] + R[2, 0]) / s])
    elif R[1, 1] > R[2, 2]:
        s = 2.0 * np.sqrt(1.0 + R[1, 1] - R[0, 0] - R[2, 2])
        q = np.array([(R[0, 2] - R[2, 0]) / s, (R[0, 1] + R[1, 0]) / s, 0.25 * s, (R[1, 2] + R[2, 1]) / s])
    else:
        s = 2.0 * np.sqrt(1.0 + R[2, 2] - R[0, 0] - R[1, 1])
        q = np.array([(R[1, 0] - R[0, 1]) / s, (R[0, 2] + R[2, 0]) / s, (R[1, 2] + R[2, 1]) / s, 0.25 * s])
    q = quat_normalize(q)
    return q if q[0] >= 0 else -q


def quat_from_axis_angle(axis: np.ndarray, angle: float) -> np.ndarray:
    axis = np.asarray(axis, dtype=float)
    axis = axis / np.linalg.norm(axis)
    return np.concatenate([[np.cos(angle / 2.0)], np.sin(angle / 2.0) * axis])


def quat_from_yaw(yaw: float) -> np.ndarray:
    return np.array([np.cos(yaw / 2.0), 0.0, 0.0, np.sin(yaw / 2.0)])


def rot_z(yaw: float) -> np.ndarray:
    c, s = np.cos(yaw), np.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def quat_xyzw_to_wxyz(q: np.ndarray) -> np.ndarray:
    return np.array([q[3], q[0], q[1], q[2]])


def quat_wxyz_to_xyzw(q: np.ndarray) -> np.ndarray:
    return np.array([q[1], q[2], q[3], q[0]])


def R_C_B(gimbal_angle: float) -> np.ndarray:
    """The paper's gimbal rotation ^C_B R(theta); theta = 0 looks down the body -z axis."""
    c, s = np.cos(gimbal_angle), np.sin(gimbal_angle)
    return np.array([[0.0, -1.0, 0.0], [-c, 0.0, -s], [s, 0.0, -c]])


def tilt_angle(q_N_B: np.ndarray) -> float:
    """Angle (rad) between z_B and z_N for a wxyz quaternion."""
    return float(np.arccos(np.clip(1.0 - 2.0 * (q_N_B[1] ** 2 + q_N_B[2] ** 2), -1.0, 1.0)))


def so3_exp(rotvec: np.ndarray) -> np.ndarray:
    """Rotation matrix (3, 3) of a rotation vector (3,) in rad (Rodrigues); exact at any angle."""
    w = np.asarray(rotvec, dtype=float)
    a = float(np.sqrt(w @ w))
    K = skew(w)
    if a < 1e-8:  # second-order series: error below 1e-24
        return np.eye(3) + K + 0.5 * (K @ K)
    return np.eye(3) + (np.sin(a) / a) * K + ((1.0 - np.cos(a)) / (a * a)) * (K @ K)


def so3_log(R: np.ndarray) -> np.ndarray:
    """Rotation vector (3,) in rad, |w| <= pi, of a rotation matrix (3, 3): so3_exp(so3_log(R)) == R."""
    R = np.asarray(R, dtype=float)
    c = float(np.clip(0.5 * (np.trace(R) - 1.0), -1.0, 1.0))
    a = float(np.arccos(c))
    v = np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]])
    if a < 1e-6:  # sin(a)/a -> 1
        return 0.5 * v
    if a < np.pi - 1e-4:
        return (0.5 * a / np.sin(a)) * v
    # near pi: axis from the symmetric part, sign from the (small) antisymmetric part
    B = 0.5 * (R + np.eye(3))
    i = int(np.argmax(np.diag(B)))
    axis = B[:, i] / np.sqrt(max(B[i, i], 1e-300))
    if axis @ v < 0.0:
        axis = -axis
    return a * axis / np.linalg.norm(axis)


def quat_from_rotvec(rotvec: np.ndarray) -> np.ndarray:
    """Unit quaternion wxyz of a rotation vector (3,) in rad: quat_to_rot(q) == so3_exp(rotvec)."""
    w = np.asarray(rotvec, dtype=float)
    a = float(np.sqrt(w @ w))
    if a < 1e-8:
        q = np.array([1.0, 0.5 * w[0], 0.5 * w[1], 0.5 * w[2]])
        return q / np.linalg.norm(q)
    s = np.sin(0.5 * a) / a
    return np.array([np.cos(0.5 * a), s * w[0], s * w[1], s * w[2]])


# ---------------------------------------------------------------- yaw / tilt / hemisphere helpers
# (used by the MPC and its controllers; quaternions wxyz as everywhere in this module)


def yaw_of_quat(q: np.ndarray) -> float:
    """Yaw (rad, z-y-x Euler) of a wxyz quaternion q_X_Y: the heading of x_Y in X's x-y plane."""
    w, x, y, z = (float(c) for c in q)
    return float(np.arctan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z)))


def parent_z_in_child(q_X_Y: np.ndarray) -> np.ndarray:
    """z_X expressed in Y (the third row of R_X_Y), (3,), for a unit wxyz quaternion."""
    w, x, y, z = q_X_Y
    return np.array([2.0 * (x * z - w * y), 2.0 * (y * z + w * x), 1.0 - 2.0 * (x * x + y * y)])


def align_quaternion_signs(q_seq: np.ndarray, q0: np.ndarray) -> np.ndarray:
    """Copy of q_seq (K, 4) with each quaternion in the hemisphere of its predecessor, starting
    from q0 (4,): q and -q are one rotation, so a quadratic cost on q - q_ref (or a linearization)
    then sees the rotation error and not the distance between q and -q."""
    q = np.array(q_seq, dtype=float)
    prev = np.vstack([np.asarray(q0, dtype=float)[None, :], q[:-1]])
    signs = np.cumprod(np.where(np.einsum("ij,ij->i", q, prev) < 0.0, -1.0, 1.0))
    return q * signs[:, None]


def in_hemisphere_of(q: np.ndarray, q_ref: np.ndarray) -> np.ndarray:
    """q or -q, whichever has a non-negative dot product with q_ref (both wxyz (4,))."""
    q = np.asarray(q, dtype=float)
    return -q if float(np.dot(q, q_ref)) < 0.0 else q.copy()
