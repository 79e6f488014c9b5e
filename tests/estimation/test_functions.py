"""The filter's CasADi functions are the model's: the state step is ActivePerceptionModel.F, the
error-state and measurement Jacobians match finite differences of the model's own functions."""

import numpy as np
import pytest

from common.config import VehicleConfig
from common.model import ActivePerceptionModel, ModelParams, consistent_image_state, target_in_camera_np
from common.rotations import R_C_B, quat_from_rotvec, quat_mul, quat_to_rot, so3_exp, so3_log
from uav_agent.estimation.functions import NE_BASE, ErrorStateModel, euler_velocity_jump

IDX = [0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 12]  # all but (u_I, v_I)


@pytest.fixture(scope="module")
def params():
    v = VehicleConfig()
    return ModelParams.from_config(v.camera, v.gimbal)


@pytest.fixture(scope="module")
def model(params):
    return ErrorStateModel(params, 3, [0.3, 0.1, 0.1, 0.1, 0.2], [0.2] * 3 + [0.05] * 3, 0.01)


def random_state(rng, params):
    x = np.zeros(13)
    x[0:3] = rng.uniform([-1.5, -1.5, 1.5], [1.5, 1.5, 3.0])
    x[3:6] = rng.normal(0, 1.0, 3)
    x[6:10] = quat_from_rotvec(rng.normal(0, 0.3, 3))
    x[12] = rng.uniform(-0.6, 0.6)
    return consistent_image_state(x, params)


def boxplus(x, d):
    y = x.copy()
    y[0:6] += d[0:6]
    y[6:10] = quat_mul(quat_from_rotvec(d[6:9]), x[6:10])
    y[12] += d[9]
    return y


def boxminus(a, b):
    return np.concatenate([a[0:6] - b[0:6], so3_log(quat_to_rot(a[6:10]) @ quat_to_rot(b[6:10]).T), [a[12] - b[12]]])


def test_step_is_the_model_rk4(model, params):
    rng = np.random.default_rng(0)
    for dt in (0.01, 0.037):
        F = ActivePerceptionModel(params, dt).F
        for _ in range(10):
            x = random_state(rng, params)
            u = np.array([9.81 + rng.normal(), *rng.normal(0, 0.5, 3), rng.normal()])
            psi = np.concatenate([rng.normal(0, 1, 3), rng.normal(0, 0.5, 3)])
            b = rng.normal(0, 0.2, 3)
            s = np.concatenate([x, b])
            x_next = model.step(s, u, psi, dt)[0]
            # the bias adds to the relative acceleration: the model sees a_N - b
            ref = np.asarray(F(x, u, psi - np.concatenate([b, np.zeros(3)]))).ravel()
            assert np.max(np.abs(x_next[IDX] - ref[IDX])) < 1e-12
            assert np.array_equal(x_next[10:12], x[10:12])  # (u_I, v_I) passed through


def test_transition_matches_finite_differences_of_the_model_step(model, params):
    rng = np.random.default_rng(1)
    h, eps = 0.01, 1e-6
    F = ActivePerceptionModel(params, h).F
    for _ in range(5):
        x = random_state(rng, params)
        u = np.array([9.81, *rng.normal(0, 0.5, 3), 0.3])
        psi = np.concatenate([rng.normal(0, 1, 3), [0, 0, 0.4]])
        b = rng.normal(0, 0.2, 3)
        _, Phi, Qd = model.step(np.concatenate([x, b]), u, psi, h)
        Phi = np.array(Phi)

        def f(d):
            a_eff = psi - np.concatenate([b + d[NE_BASE:], np.zeros(3)])
            return np.asarray(F(boxplus(x, d[:NE_BASE]), u, a_eff)).ravel()

        x1 = f(np.zeros(13))
        J = np.zeros((13, 13))
        for i in range(13):
            d = np.zeros(13)
            d[i] = eps
            J[:NE_BASE, i] = (boxminus(f(d), x1) - boxminus(f(-d), x1)) / (2 * eps)
        J[NE_BASE:, NE_BASE:] = np.eye(3)
        # Phi = I + A h + (A h)^2 / 2 with A at the step's start: it misses how R_N_B turns during
        # the step, ~ T |Omega_B| h^2 / 2 = 2.5e-4 on d v / d phi, whose entries are ~ T h = 0.1
        assert np.max(np.abs(Phi - J)) < 1e-3
        assert np.allclose(Qd, Qd.T) and np.min(np.linalg.eigvalsh(Qd)) > -1e-15


def test_measurement_jacobians_match_finite_differences(model, params):
    rng = np.random.default_rng(2)
    eps = 1e-6
    for _ in range(5):
        x = random_state(rng, params)
        R0, p0, H_tag = (np.array(a) for a in model.tag(x))
        assert np.allclose(R0, R_C_B(x[12]) @ quat_to_rot(x[6:10]).T)
        assert np.allclose(p0, target_in_camera_np(x, params))
        up0, H_up = (np.array(a) for a in model.tilt(x))
        uv0, H_uv = (np.array(a) for a in model.image(x))
        assert np.allclose(uv0, consistent_image_state(x, params)[10:12])
        for i in range(NE_BASE):
            d = np.zeros(NE_BASE)
            d[i] = eps
            xp, xm = boxplus(x, d), boxplus(x, -d)
            Rp, pp, _ = model.tag(xp)
            Rp, pp = np.array(Rp), np.array(pp)
            Rm, pm, _ = model.tag(xm)
            fd = np.concatenate([so3_log(Rp @ np.array(Rm).T), pp - np.array(pm)]) / (2 * eps)
            assert np.allclose(H_tag[:, i], fd, atol=1e-6)
            fd_up = (np.array(model.tilt(xp)[0]) - np.array(model.tilt(xm)[0])) / (2 * eps)
            assert np.allclose(H_up[:, i], fd_up, atol=1e-6)
            fd_uv = (np.array(model.image(xp)[0]) - np.array(model.image(xm)[0])) / (2 * eps)
            assert np.allclose(H_uv[:, i], fd_uv, atol=1e-3)
        assert np.all(H_tag[:, NE_BASE:] == 0) and np.all(H_up[:, NE_BASE:] == 0)


def test_euler_velocity_jump_is_the_integral_of_the_beta_term():
    """-[beta]x p integrated over a ramp of Omega_N from w0 to w1 tends to the jump as the ramp
    shortens (p fixed)."""
    p = np.array([1.0, -0.5, 2.0])
    w0, w1 = np.array([0, 0, 0.1]), np.array([0, 0, 0.6])
    v_new, J = euler_velocity_jump(p, np.zeros(3), w1 - w0)
    beta = (w1 - w0) / 1e-3
    assert np.allclose(v_new, -np.cross(beta, p) * 1e-3)
    assert np.allclose(J @ p, v_new)


def test_rotation_helpers():
    rng = np.random.default_rng(3)
    for _ in range(200):
        w = rng.normal(size=3)
        w *= rng.uniform(0, np.pi - 1e-3) / np.linalg.norm(w)
        assert np.allclose(so3_log(so3_exp(w)), w, atol=1e-9)
        assert np.allclose(quat_to_rot(quat_from_rotvec(w)), so3_exp(w), atol=1e-12)
    assert np.allclose(so3_exp(so3_log(so3_exp([0, 0, np.pi - 1e-9]))), so3_exp([0, 0, np.pi - 1e-9]), atol=1e-7)
    assert np.allclose(so3_log(np.eye(3)), 0.0) and np.allclose(quat_from_rotvec(np.zeros(3)), [1, 0, 0, 0])
