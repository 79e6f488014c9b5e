"""Frames of the camera pose helpers, checked against the project's model and by differences."""

import numpy as np
import pytest

from common.config import load_vehicle
from common.model import ModelParams
from common.rotations import quat_from_axis_angle, quat_mul, quat_to_rot, R_C_B
from sim.render.world import RenderWorld, camera_pose_in_W, camera_velocity, world_from_truth
from sim.sensors import relative_state
from sim.ugv import UGVState


def _random_state(rng):
    q = quat_from_axis_angle(rng.standard_normal(3), rng.uniform(0, 0.6))
    q = quat_mul(quat_from_axis_angle([0, 0, 1], rng.uniform(-3, 3)), q)
    return rng.uniform(-5, 5, 3) + [0, 0, 4], q, rng.uniform(-1.2, 1.2)


def test_camera_pose_matches_the_model(vehicle_cfg=None):
    vehicle = load_vehicle()
    params = ModelParams.from_config(vehicle.camera, vehicle.gimbal)
    p_C_in_B = np.array(vehicle.gimbal.p_C_in_B_m)
    rng = np.random.default_rng(0)
    for _ in range(20):
        p_B, q, theta = _random_state(rng)
        ugv = UGVState(t_s=0.0, p_N_in_W=np.array([rng.uniform(-3, 3), rng.uniform(-3, 3), 0.0]),
                       yaw_rad=rng.uniform(-3, 3), v_x=0.0, a_x=0.0, omega_z=0.0)
        _, p_N_in_C = relative_state(p_B, np.zeros(3), q, ugv, theta, params)
        R_W_C, p_C = camera_pose_in_W(p_B, q, theta, p_C_in_B)
        assert np.allclose(R_W_C.T @ (ugv.p_N_in_W - p_C), p_N_in_C, atol=1e-9)
        assert np.allclose(R_W_C.T @ R_W_C, np.eye(3), atol=1e-12)


def test_camera_velocity_by_finite_differences():
    rng = np.random.default_rng(1)
    p_C_in_B = np.array([0.08, 0.0, -0.06])
    dt = 1e-6
    for _ in range(10):
        p_B, q, theta = _random_state(rng)
        v_B, w_B, theta_dot = rng.standard_normal(3), rng.standard_normal(3), rng.standard_normal()
        R0, c0 = camera_pose_in_W(p_B, q, theta, p_C_in_B)
        q1 = quat_mul(q, quat_from_axis_angle(w_B, np.linalg.norm(w_B) * dt))
        R1, c1 = camera_pose_in_W(p_B + v_B * dt, q1, theta + theta_dot * dt, p_C_in_B)
        v_C, w_C = camera_velocity(v_B, w_B, q, theta, theta_dot, p_C_in_B)
        assert np.allclose((c1 - c0) / dt, v_C, atol=1e-4)
        dR = R0.T @ R1
        w_fd = np.array([dR[2, 1] - dR[1, 2], dR[0, 2] - dR[2, 0], dR[1, 0] - dR[0, 1]]) / (2 * dt)
        assert np.allclose(w_fd, w_C, atol=1e-4)


def test_world_from_truth_and_bad_worlds():
    w = world_from_truth(0.5, [0, 0, 2], [1, 0, 0], [1, 0, 0, 0], [0, 0, 0], 0.0, 0.0, [0, 0, 0], [1, 0, 0], 0.3,
                         v_N_in_W=[1, 0, 0])
    assert np.allclose(w.R_W_C, R_C_B(0.0).T) and w.t_s == 0.5 and w.yaw_N_rad == 0.3
    assert np.allclose(quat_to_rot(np.array([1.0, 0, 0, 0])) @ R_C_B(0.0).T @ [0, 0, 1], [0, 0, -1])  # looks down
    good = dict(t_s=0.0, R_W_C=np.eye(3), p_C_in_W=np.zeros(3), p_N_in_W=np.zeros(3), yaw_N_rad=0.0)
    for bad in ({"R_W_C": 2 * np.eye(3)}, {"p_C_in_W": [0, np.nan, 0]}, {"p_N_in_W": [0, 0]}, {"t_s": float("inf")},
                {"exposure_s": -1.0}):
        with pytest.raises(ValueError):
            RenderWorld(**{**good, **bad})
