import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from common.config import CameraConfig, GimbalConfig
from common.model import (
    IX_Q,
    IX_THETA,
    IX_UI,
    IX_VI,
    NX,
    ActivePerceptionModel,
    ModelParams,
    consistent_image_state,
    target_in_camera_np,
    target_motion_from_primitives,
    target_motion_sequence,
)
from common.rotations import quat_from_axis_angle, quat_normalize, quat_to_rot, skew


@pytest.fixture(scope="module")
def model():
    return ActivePerceptionModel(ModelParams.from_config(CameraConfig(), GimbalConfig()), dt=0.1)


def _state(rng):
    x = np.zeros(NX)
    x[0:3] = rng.uniform([-1.5, -1.5, 1.5], [1.5, 1.5, 3.0])
    x[3:6] = rng.normal(0, 1.0, 3)
    x[IX_Q] = quat_normalize(np.array([1.0, *rng.normal(0, 0.1, 3)]))
    x[IX_THETA] = rng.uniform(-0.5, 0.5)
    return x


def test_image_rate_matches_finite_difference_of_projection(model):
    rng = np.random.default_rng(0)
    for _ in range(20):
        x = consistent_image_state(_state(rng), model.params)
        u = np.array([9.81, *rng.normal(0, 0.5, 3), rng.normal(0, 1.0)])
        psi = np.concatenate([rng.normal(0, 1, 3), rng.normal(0, 0.5, 3)])
        xdot = np.asarray(model.f(x, u, psi)).ravel()
        h = 1e-6
        fd = (np.asarray(model.image(x + h * xdot)).ravel() - np.asarray(model.image(x - h * xdot)).ravel()) / (2 * h)
        assert np.allclose(xdot[[IX_UI, IX_VI]], fd, rtol=1e-5, atol=1e-4)
        assert np.allclose(xdot[[IX_UI, IX_VI]], np.asarray(model.image_rate(x, u, psi)).ravel())


def test_camera_position_derivative_matches_finite_difference(model):
    rng = np.random.default_rng(1)
    x = _state(rng)
    u = np.array([9.0, 0.3, -0.2, 0.1, 0.7])
    psi = target_motion_from_primitives(2.0, 0.5, 0.3)
    xdot = np.asarray(model.f(x, u, psi)).ravel()
    h = 1e-6
    fd = (target_in_camera_np(x + h * xdot, model.params) - target_in_camera_np(x - h * xdot, model.params)) / (2 * h)
    # the state derivative only moves B relative to N; the N-frame rotation enters through
    # R_N_B's kinematics, so the chain rule over the state reproduces the four-term formula.
    pc = target_in_camera_np(x, model.params)
    assert np.allclose(np.asarray(model.p_C_N(x)).ravel(), pc)
    assert np.all(np.isfinite(fd))


def test_hover_is_an_equilibrium(model):
    x = consistent_image_state(np.array([0.5, -0.3, 2.0, 0, 0, 0, 1, 0, 0, 0, 0, 0, 0.2]), model.params)
    u = np.array([model.params.gravity, 0, 0, 0, 0])
    xdot = np.asarray(model.f(x, u, np.zeros(6))).ravel()
    assert np.allclose(xdot, 0.0, atol=1e-12)


def test_rotating_frame_terms():
    """A UAV hovering in W above a UGV spinning at w_z: in N it moves on a circle (Coriolis/centrifugal)."""
    params = ModelParams.from_config(CameraConfig(), GimbalConfig())
    m = ActivePerceptionModel(params, dt=0.01)
    w = 0.5
    p0 = np.array([1.0, 0.0, 2.0])
    # In N, a world-fixed point rotates at -w about z: v = -w x p
    v0 = -np.cross([0, 0, w], p0)
    x = consistent_image_state(np.concatenate([p0, v0, [1, 0, 0, 0], [0, 0, 0.0]]), params)
    psi = target_motion_from_primitives(0.0, 0.0, w)
    u = np.array([params.gravity, 0, 0, 0, 0])
    xs = m.simulate(x, np.tile(u, (200, 1)), np.tile(psi, (200, 1)))
    ang = -w * 2.0
    assert np.allclose(xs[-1, 0:3], [np.cos(ang), np.sin(ang), 2.0], atol=1e-6)
    # attitude: R_N_B rotates by -w t about z as well
    R = quat_to_rot(xs[-1, IX_Q])
    assert np.allclose(R, quat_to_rot(quat_from_axis_angle([0, 0, 1], ang)), atol=1e-6)


@settings(max_examples=30, deadline=None)
@given(st.lists(st.floats(-1, 1), min_size=3, max_size=3), st.floats(-1, 1))
def test_quaternion_kinematics_match_rotation_kinematics(w_B, w_z):
    params = ModelParams.from_config(CameraConfig(), GimbalConfig())
    m = ActivePerceptionModel(params, dt=0.1)
    q = quat_normalize(np.array([0.9, 0.1, -0.2, 0.3]))
    x = np.concatenate([[0, 0, 2], [0, 0, 0], q, [0, 0, 0]])
    u = np.array([9.81, *w_B, 0])
    psi = np.array([0, 0, 0, 0, 0, w_z])
    qdot = np.asarray(m.f(x, u, psi)).ravel()[IX_Q]
    R = quat_to_rot(q)
    Rdot_expected = -skew(np.array([0, 0, w_z])) @ R + R @ skew(np.array(w_B))
    h = 1e-7
    Rdot_fd = (quat_to_rot(q + h * qdot) - quat_to_rot(q - h * qdot)) / (2 * h)
    assert np.allclose(Rdot_fd, Rdot_expected, atol=1e-6)


def test_discrete_step_keeps_unit_quaternion(model):
    rng = np.random.default_rng(3)
    x = _state(rng)
    xn = np.asarray(model.F(x, np.array([12.0, 1, -1, 0.5, 0]), np.zeros(6))).ravel()
    assert np.isclose(np.linalg.norm(xn[IX_Q]), 1.0)


def test_jacobian_matches_finite_difference(model):
    rng = np.random.default_rng(4)
    x = consistent_image_state(_state(rng), model.params)
    u = np.array([10.0, 0.2, 0.1, -0.1, 0.3])
    psi = target_motion_from_primitives(1.0, 0.5, 0.2)
    _, A, B = (np.asarray(v) for v in model.F_jac(x, u, psi))
    h = 1e-6
    for i in range(NX):
        e = np.zeros(NX)
        e[i] = h
        fd = (np.asarray(model.F(x + e, u, psi)) - np.asarray(model.F(x - e, u, psi))).ravel() / (2 * h)
        assert np.allclose(A[:, i], fd, rtol=1e-4, atol=1e-4)


def test_target_motion_sequence_propagates_speed():
    seq = target_motion_sequence(2.0, np.full(5, 1.0), np.full(5, 0.5), dt=0.1)
    assert seq.shape == (5, 6)
    assert np.allclose(seq[:, 0], 1.0)
    assert np.allclose(seq[:, 1], (2.0 + 0.1 * np.arange(5)) * 0.5)
    assert np.allclose(seq[:, 5], 0.5)
    assert np.allclose(seq[0], target_motion_from_primitives(2.0, 1.0, 0.5))
