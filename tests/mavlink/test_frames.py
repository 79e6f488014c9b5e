"""NED/FRD <-> W (ENU) / B (FLU), thrust normalization and the gimbal-angle mapping, both ways."""

import math

import numpy as np
import pytest

from common.config import GRAVITY_M_S2
from common.rotations import R_C_B, quat_from_axis_angle, quat_to_rot
from uav_agent.mavlink import frames

RNG = np.random.default_rng(7)


def random_quats(n):
    q = RNG.standard_normal((n, 4))
    return q / np.linalg.norm(q, axis=1, keepdims=True)


def same_rotation(q1, q2, tol=1e-9):
    return np.allclose(quat_to_rot(q1), quat_to_rot(q2), atol=tol)


def test_vectors_map_axes_and_round_trip():
    # NED north / east / down are W's +y / +x / -z
    assert np.allclose(frames.ned_to_w([1, 0, 0]), [0, 1, 0])
    assert np.allclose(frames.ned_to_w([0, 1, 0]), [1, 0, 0])
    assert np.allclose(frames.ned_to_w([0, 0, 1]), [0, 0, -1])
    # FRD forward / right / down are FLU's +x / -y / -z
    assert np.allclose(frames.frd_to_flu([1, 2, 3]), [1, -2, -3])
    for v in RNG.standard_normal((20, 3)):
        assert np.allclose(frames.w_to_ned(frames.ned_to_w(v)), v)
        assert np.allclose(frames.ned_to_w(frames.w_to_ned(v)), v)
        assert np.allclose(frames.flu_to_frd(frames.frd_to_flu(v)), v)
    assert np.allclose(frames.ned_to_w([1, 2, 3]), frames.R_NED_W @ [1, 2, 3])


def test_attitude_is_the_composition_of_the_frame_changes_both_ways():
    for q in random_quats(50):
        q_W_B = frames.q_ned_frd_to_w_b(q)
        R_expected = frames.R_NED_W @ quat_to_rot(q) @ frames.R_FRD_FLU  # R_W_NED R_NED_FRD R_FRD_FLU
        assert np.allclose(quat_to_rot(q_W_B), R_expected, atol=1e-12)
        assert q_W_B[0] >= 0
        assert same_rotation(frames.q_w_b_to_ned_frd(q_W_B), q)
        assert same_rotation(frames.q_ned_frd_to_w_b(frames.q_w_b_to_ned_frd(q)), q)


def test_known_attitudes():
    # level, nose north in NED (identity) = yaw +90 deg in ENU (x_B along W's +y)
    q_W_B = frames.q_ned_frd_to_w_b([1, 0, 0, 0])
    assert np.allclose(quat_to_rot(q_W_B)[:, 0], [0, 1, 0])
    assert np.allclose(quat_to_rot(q_W_B)[:, 2], [0, 0, 1])  # z_B up
    # nose up 10 deg in NED: x_B gains +z in W
    q = frames.quat_from_euler_zyx(0.0, math.radians(10), 0.0)
    assert quat_to_rot(frames.q_ned_frd_to_w_b(q))[2, 0] == pytest.approx(math.sin(math.radians(10)))
    # roll right 10 deg: the left wing (y_FLU) rises
    q = frames.quat_from_euler_zyx(math.radians(10), 0.0, 0.0)
    assert quat_to_rot(frames.q_ned_frd_to_w_b(q))[2, 1] == pytest.approx(math.sin(math.radians(10)))


def test_euler_round_trip():
    for _ in range(50):
        r, p, y = RNG.uniform(-3, 3), RNG.uniform(-1.5, 1.5), RNG.uniform(-3, 3)
        assert np.allclose(frames.euler_zyx_from_quat(frames.quat_from_euler_zyx(r, p, y)), (r, p, y), atol=1e-9)


def test_thrust_normalization_both_ways():
    hover = 0.4
    assert frames.thrust_to_normalized(GRAVITY_M_S2, hover) == pytest.approx(hover)
    assert frames.thrust_to_normalized(2 * GRAVITY_M_S2, hover) == pytest.approx(0.8)
    assert frames.thrust_to_normalized(100.0, hover) == 1.0  # clipped
    assert frames.thrust_to_normalized(-3.0, hover) == 0.0
    for T in np.linspace(0.0, GRAVITY_M_S2 / hover, 11):
        assert frames.normalized_to_thrust(frames.thrust_to_normalized(T, hover), hover) == pytest.approx(T)
    with pytest.raises(ValueError):
        frames.thrust_to_normalized(math.nan, hover)
    with pytest.raises(ValueError):
        frames.thrust_to_normalized(9.0, 0.0)
    with pytest.raises(ValueError):
        frames.normalized_to_thrust(0.5, 1.5)


def test_gimbal_angle_is_pitch_plus_90_deg():
    assert frames.gimbal_angle_from_pitch(math.radians(-90)) == pytest.approx(0.0)  # straight down
    assert frames.gimbal_angle_from_pitch(0.0) == pytest.approx(math.pi / 2)  # horizon, forward
    for phi in np.linspace(-2.0, 0.5, 9):
        assert frames.pitch_from_gimbal_angle(frames.gimbal_angle_from_pitch(phi)) == pytest.approx(phi)
        # from the definitions: MAVLink optical axis [cos phi, 0, -sin phi] in FRD, the paper's z_C in B
        axis_flu = frames.frd_to_flu([math.cos(phi), 0.0, -math.sin(phi)])
        z_C_in_B = R_C_B(frames.gimbal_angle_from_pitch(phi))[2, :]  # third row of R_C_B = z_C in B
        assert np.allclose(axis_flu, z_C_in_B, atol=1e-12)


def test_gimbal_device_quaternion_round_trip_with_tilted_vehicle():
    for theta in np.linspace(-1.4, 1.4, 8):
        for q_W_B in [np.array([1.0, 0, 0, 0]), quat_from_axis_angle([0.2, 1.0, 0.3], 0.4),
                      quat_from_axis_angle([1.0, -0.4, 2.0], -0.7)]:
            q_V_G = frames.device_q_from_gimbal_angle(theta, q_W_B)
            assert frames.gimbal_angle_from_device_q(q_V_G, q_W_B) == pytest.approx(theta, abs=1e-9)
    # a level vehicle: the device reports pitch phi = theta - 90 deg, no roll, no yaw
    q = frames.device_q_from_gimbal_angle(0.3, np.array([1.0, 0, 0, 0]))
    roll, pitch, yaw = frames.euler_zyx_from_quat(q)
    assert (roll, yaw) == (pytest.approx(0.0, abs=1e-9), pytest.approx(0.0, abs=1e-9))
    assert pitch == pytest.approx(0.3 - math.pi / 2)
    # a vehicle pitched nose-down by 20 deg carries the camera with it: the horizon-relative pitch drops by 20 deg
    q_nose_down = frames.q_ned_frd_to_w_b(frames.quat_from_euler_zyx(0.0, math.radians(-20), 0.0))
    pitch = frames.euler_zyx_from_quat(frames.device_q_from_gimbal_angle(1.0, q_nose_down))[1]
    assert pitch == pytest.approx(1.0 - math.pi / 2 - math.radians(20))


def test_gimbal_earth_frame_quaternion_to_vehicle_frame():
    q_V_G = frames.device_q_from_gimbal_angle(0.5, np.array([1.0, 0, 0, 0]))
    yaw = 1.1
    q_yaw = np.array([math.cos(yaw / 2), 0, 0, math.sin(yaw / 2)])
    from common.rotations import quat_mul

    q_E_G = quat_mul(q_yaw, q_V_G)
    assert same_rotation(frames.gimbal_q_earth_to_vehicle(q_E_G, yaw), q_V_G)


def test_yaw_both_ways():
    assert frames.yaw_ned_to_w(0.0) == pytest.approx(math.pi / 2)  # north = W's +y
    assert frames.yaw_ned_to_w(math.pi / 2) == pytest.approx(0.0)  # east = W's +x
    for yaw in np.linspace(-3.1, 3.1, 13):
        assert frames.yaw_w_to_ned(frames.yaw_ned_to_w(yaw)) == pytest.approx(yaw)
        q_ned = frames.quat_from_euler_zyx(0.0, 0.0, yaw)
        R = quat_to_rot(frames.q_ned_frd_to_w_b(q_ned))
        assert math.atan2(R[1, 0], R[0, 0]) == pytest.approx(frames.yaw_ned_to_w(yaw))
