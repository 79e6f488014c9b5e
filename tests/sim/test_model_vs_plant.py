"""The MPC's model against the simulator: under random open-loop inputs and a moving, turning UGV,
the RK4 model ``common.model.ActivePerceptionModel`` predicts the relative state and the image
coordinates over 1 s close to the plants' truth transformed into N (``sim.sensors``).

The model is fed the commanded inputs (T, Omega_B, theta_dot) and the UGV's *true* target motion
Psi (mean over each model step), so what remains is what the model leaves out of the plant.

Tolerances (max over the 1 s and 6 seeds; measured here: 0.18 m, 0.35 m/s, 22 px, 0.014 rad for
both dt 0.01 and dt 0.1 -- the RK4 step adds little once Psi is the interval mean), from the
model's omissions:

- body-rate loop lag (rotorpy's P loop k_w = 25 /s with motor lag tau_m = 0.02 s: 63 % in 0.049 s)
  -- the model takes the commanded rates as the true ones. Random rates of up to 0.4 rad/s held
  0.1 s make attitude errors of ~tau * dOmega ~ 0.02 rad, i.e. ~0.2 m/s^2 of horizontal
  acceleration error: ~0.1 m over 1 s (measured 0.10 m with aero off);
- aerodynamics (rotor H-force drag, induced inflow, parasitic drag, translational lift): at the
  2-4 m/s world airspeed of the UAV riding with the UGV, ~0.3-0.6 N of drag on 2 kg, up to
  0.3 m/s^2: another ~0.07-0.15 m over 1 s;
- motor lag on thrust steps of +-1.5 m/s^2: 0.02 s * 1.5 m/s^2 ~ 0.03 m/s -> ~0.03 m;
- the beta (angular acceleration of N) term: excluded here by a steady UGV yaw rate; the second
  test shows it is what dominates when the UGV's yaw rate steps.

Hence position < 0.25 m, velocity < 0.5 m/s, image < 30 px (at ~2.2 m range a 0.2 m position
error is ~0.09 rad * ~235 px/rad ~ 21 px, plus the attitude error of ~0.02 rad ~ 5 px), gimbal
angle < 0.02 rad (servo lag 0.03 s * rate changes of <= 0.5 rad/s ~ 0.015 rad).
"""

import math

import numpy as np
import pytest

from common.config import GRAVITY_M_S2
from common.model import ActivePerceptionModel, ModelParams, target_motion_from_primitives
from common.rotations import quat_from_yaw, rot_z
from sim.gimbal import GimbalServo
from sim.quadrotor import QuadrotorPlant
from sim.scenario import pointing_angle
from sim.sensors import relative_state
from sim.ugv import UGVPlant

DT = 0.01
N = 100  # 1 s
HOLD = 10  # inputs held 0.1 s (one model step at dt 0.1)

POS_TOL_M = 0.25
VEL_TOL_M_S = 0.5
IMAGE_TOL_PX = 30.0
THETA_TOL_RAD = 0.02


@pytest.fixture(scope="module")
def params(vehicle):
    return ModelParams.from_config(vehicle.camera, vehicle.gimbal)


@pytest.fixture(scope="module")
def models(params):
    return {dt: ActivePerceptionModel(params, dt) for dt in (0.01, 0.1)}


def simulate(vehicle, sim_cfg, params, rng, speeds, yaw_rates, inputs=None, omega0=None):
    """Open-loop plants over N steps from a UGV at 2 m/s turning at omega0 (default yaw_rates[0]);
    the UGV takes (speeds[i], yaw_rates[i]) from step 50 i.

    Returns truth states (N+1, 13), commanded inputs (N, 5), true Psi per step (N, 6)."""
    omega0 = yaw_rates[0] if omega0 is None else omega0
    ugv = UGVPlant(vehicle.ugv, (0.0, 0.0), 0.3, v0_m_s=2.0, omega0_rad_s=omega0)
    us = ugv.state
    p_B_in_N = np.array([1.0, 0.0, 2.0])
    R = rot_z(us.yaw_rad)
    p0 = us.p_N_in_W + R @ p_B_in_N
    v0 = us.v_N_in_W + R @ np.array([-us.omega_z * p_B_in_N[1], us.omega_z * p_B_in_N[0], 0.0])
    quad = QuadrotorPlant(vehicle.quadrotor, sim_cfg.quadrotor, p0, v0, quat_from_yaw(us.yaw_rad))
    gim = GimbalServo(vehicle.gimbal, sim_cfg.gimbal, pointing_angle(p_B_in_N, 0.0, np.array(vehicle.gimbal.p_C_in_B_m)))
    if inputs is None:
        n = N // HOLD
        inputs = np.column_stack(
            [
                GRAVITY_M_S2 + rng.uniform(-1.5, 1.5, n),
                rng.uniform(-0.4, 0.4, (n, 2)),
                rng.uniform(-0.3, 0.3, n),
                rng.uniform(-0.5, 0.5, n),
            ]
        )
    U = np.repeat(inputs, HOLD, axis=0)[:N]

    def truth():
        q = quad.state
        return relative_state(q.p_B_in_W, q.v_B_in_W, q.q_W_B, ugv.state, gim.angle_rad, params)[0]

    X = [truth()]
    PSI = []
    for k in range(N):
        if k % 50 == 0:
            ugv.set_command(speeds[k // 50], yaw_rates[k // 50])
        before = ugv.state
        quad.step(U[k, 0], U[k, 1:4], DT)
        gim.set_rate(U[k, 4])
        gim.step(DT)
        after = ugv.step(DT)
        # true mean target motion over the step: a_x of the step, mean speed and yaw rate
        PSI.append(
            target_motion_from_primitives(0.5 * (before.v_x + after.v_x), after.a_x, 0.5 * (before.omega_z + after.omega_z))
        )
        X.append(truth())
    return np.array(X), U, np.array(PSI)


def rollout(model, x0, U, PSI):
    every = int(round(model.dt / DT))
    xs = [x0]
    x = x0
    for j in range(N // every):
        sl = slice(j * every, (j + 1) * every)
        x = np.asarray(model.F(x, U[sl][0], PSI[sl].mean(axis=0))).ravel()
        xs.append(x)
    return np.array(xs), every


def errors(X_model, X_truth, every):
    Xt = X_truth[::every]
    return {
        "pos": np.max(np.linalg.norm(X_model[:, 0:3] - Xt[:, 0:3], axis=1)),
        "vel": np.max(np.linalg.norm(X_model[:, 3:6] - Xt[:, 3:6], axis=1)),
        "img": np.max(np.hypot(X_model[:, 10] - Xt[:, 10], X_model[:, 11] - Xt[:, 11])),
        "theta": np.max(np.abs(X_model[:, 12] - Xt[:, 12])),
        "att_deg": np.max(np.degrees(2 * np.arccos(np.clip(np.abs(np.sum(X_model[:, 6:10] * Xt[:, 6:10], axis=1)), 0, 1)))),
    }


@pytest.mark.parametrize("model_dt", [0.01, 0.1])
def test_model_predicts_the_plant_over_one_second(vehicle, sim_cfg, params, models, model_dt):
    worst = {}
    for seed in range(6):
        rng = np.random.default_rng(seed)
        # moving and turning: steady yaw rate 0.3 rad/s, speed commands changing at 0 s and 0.5 s
        X, U, PSI = simulate(vehicle, sim_cfg, params, rng, speeds=rng.uniform(1.0, 4.0, 2), yaw_rates=[0.3, 0.3])
        assert np.all(np.isfinite(X[:, 10:12]))  # target stays in front of the camera
        Xm, every = rollout(models[model_dt], X[0], U, PSI)
        for k, v in errors(Xm, X, every).items():
            worst[k] = max(worst.get(k, 0.0), v)
    assert worst["pos"] < POS_TOL_M, worst
    assert worst["vel"] < VEL_TOL_M_S, worst
    assert worst["img"] < IMAGE_TOL_PX, worst
    assert worst["theta"] < THETA_TOL_RAD, worst
    assert worst["att_deg"] < 3.0, worst
    # ... and the model is not the plant: the omissions are visible
    assert worst["pos"] > 0.01


def test_a_ugv_yaw_rate_step_shows_the_omitted_beta_term(vehicle, sim_cfg, params, models):
    """UAV at hover, UGV yaw rate stepping 0 -> dw: the model (no -dOmega_N/dt x p term) misses the
    apparent tangential motion. Its size is |p| dw (T - tau (1 - exp(-T / tau))) with tau the UGV's
    yaw-rate time constant: 0.32 m for |p| = 1 m, dw = 0.4 rad/s, T = 1 s."""
    hover = np.tile([GRAVITY_M_S2, 0.0, 0.0, 0.0, 0.0], (N // HOLD, 1))
    dw = 0.4
    # aerodynamics off to isolate the beta term (drag at 2 m/s alone is ~0.1 m over 1 s)
    sim_cfg = sim_cfg.model_copy(update={"quadrotor": sim_cfg.quadrotor.model_copy(update={"aero": False})})
    X, U, PSI = simulate(vehicle, sim_cfg, params, None, [2.0, 2.0], [0.0, 0.0], inputs=hover)
    Xs, _ = rollout(models[0.01], X[0], U, PSI)
    steady = np.linalg.norm(Xs[-1, :2] - X[-1, :2])
    X, U, PSI = simulate(vehicle, sim_cfg, params, None, [2.0, 2.0], [dw, dw], inputs=hover, omega0=0.0)
    Xm, _ = rollout(models[0.01], X[0], U, PSI)
    err = np.linalg.norm(Xm[-1, :2] - X[-1, :2])
    tau = vehicle.ugv.yaw_rate_time_constant_s
    beta_effect = 1.0 * dw * (1.0 - tau * (1 - math.exp(-1.0 / tau)))
    assert steady < 0.1 * beta_effect
    assert err == pytest.approx(beta_effect, rel=0.3)
