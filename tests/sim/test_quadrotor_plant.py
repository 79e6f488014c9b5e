import numpy as np
import pytest
from rotorpy.vehicles.multirotor import Multirotor

from common.config import GRAVITY_M_S2, QuadrotorConfig
from sim.config import IntegratorConfig, QuadrotorPlantConfig
from sim.quadrotor import QuadrotorPlant, measure_rate_loop, rotorpy_params

DT = 0.01


@pytest.fixture(scope="module")
def plant_cfg():
    return QuadrotorPlantConfig()


def test_restated_derivative_equals_rotorpy(plant_cfg):
    for aero in (True, False):
        p = QuadrotorPlant(QuadrotorConfig(), plant_cfg.model_copy(update={"aero": aero}))
        rng = np.random.default_rng(0)
        for _ in range(20):
            s = np.zeros(20)
            s[0:3] = rng.normal(size=3)
            s[3:6] = rng.normal(size=3) * 5
            q = rng.normal(size=4)
            s[6:10] = q / np.linalg.norm(q) * rng.uniform(0.9, 1.1)  # unnormalized on purpose
            s[10:13] = rng.normal(size=3)
            s[13:16] = rng.normal(size=3)
            s[16:20] = rng.uniform(100, 780, 4)
            cmd = rng.uniform(0, 780, 4)
            a = p.vehicle._s_dot_fn(0.0, s, cmd)
            b = p._deriv(0.0, s, cmd)
            assert np.allclose(a, b, rtol=1e-12, atol=1e-9)


def test_thrust_to_weight_and_envelope(plant_cfg):
    quad = QuadrotorConfig()
    params = rotorpy_params(quad, plant_cfg)
    assert 4 * params["k_eta"] * params["rotor_speed_max"] ** 2 == pytest.approx(2.5 * 2.0 * GRAVITY_M_S2)
    p = QuadrotorPlant(quad, plant_cfg, p0_in_W=(0, 0, 10))
    T, w = p.saturate(100.0, np.array([3.0, -3.0, 0.2]))
    assert T == pytest.approx(quad.thrust_max_m_s2)
    assert np.allclose(w, [1.0, -1.0, 0.2])
    assert p.saturate(-5.0, np.zeros(3))[0] == 0.0
    # full thrust, level, no aero: climbs at (T/W - 1) g once the motors spun up (tau_m = 0.02 s)
    p = QuadrotorPlant(quad, plant_cfg.model_copy(update={"aero": False}), p0_in_W=(0, 0, 10))
    for _ in range(20):
        st = p.step(100.0, np.zeros(3), DT)
    assert st.a_B_in_W[2] == pytest.approx(1.5 * GRAVITY_M_S2, rel=0.01)


def test_hover_holds(plant_cfg):
    p = QuadrotorPlant(QuadrotorConfig(), plant_cfg, p0_in_W=(0, 0, 5))
    for _ in range(200):
        st = p.step(GRAVITY_M_S2, np.zeros(3), DT)
    assert np.linalg.norm(st.p_B_in_W - [0, 0, 5]) < 1e-3
    assert np.linalg.norm(st.omega_B) < 1e-6


def test_body_rate_loop_is_tight_but_not_the_model():
    r = measure_rate_loop()
    # k_w = 25 /s, tau_m = 0.02 s: 63 % in ~0.05 s, small overshoot, P-loop droop from rotor drag
    assert 0.03 < r["time_constant_s"] < 0.07
    assert r["overshoot_frac"] < 0.15
    assert r["final_rad_s"] == pytest.approx(0.5, rel=0.03)


def test_rk4_agrees_with_solve_ivp(plant_cfg):
    """Same ODE (rate loop held per step), two integrators: the cheap one is accurate."""
    rng = np.random.default_rng(3)
    u = np.repeat(
        np.column_stack([GRAVITY_M_S2 + rng.uniform(-2, 2, 5), rng.uniform(-1, 1, (5, 3))]), 10, axis=0
    )
    out = []
    for ig in (
        IntegratorConfig(kind="solve_ivp", method="RK45", rtol=1e-8, atol=1e-10),
        IntegratorConfig(kind="rk4", substeps=2, rate_loop_per_substep=False),
    ):
        p = QuadrotorPlant(QuadrotorConfig(), plant_cfg.model_copy(update={"integrator": ig}), p0_in_W=(0, 0, 10))
        for k in range(50):
            st = p.step(u[k, 0], u[k, 1:], DT)
        out.append(st)
    assert np.linalg.norm(out[0].p_B_in_W - out[1].p_B_in_W) < 1e-3
    assert np.linalg.norm(out[0].v_B_in_W - out[1].v_B_in_W) < 1e-3


def test_nonfinite_command_hovers(plant_cfg):
    p = QuadrotorPlant(QuadrotorConfig(), plant_cfg, p0_in_W=(0, 0, 5))
    st = p.step(float("nan"), np.array([np.nan, 0, 0]), DT)
    assert st.is_finite()
    assert Multirotor is type(p.vehicle)
