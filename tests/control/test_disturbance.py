"""Offset-free MPC: the disturbance observer alone, and the MPC in a pure-model closed loop whose
plant has an acceleration the model lacks (common.model's RK4 with it added, as drag or wind)."""

import numpy as np
import pytest

from common.interfaces import Observation, UGVMotion
from common.model import IP_A, IX_V, NP, ActivePerceptionModel, consistent_image_state
from common.reference import CircleReference
from uav_agent.control.config import DisturbanceSettings, MPCConfig
from uav_agent.control.controllers import make_controller
from uav_agent.control.disturbance import DisturbanceObserver

DT = 0.01
D_TRUE = np.array([-1.2, 0.6, -0.4])  # m/s^2 in N: what the plant adds to the UAV's acceleration
HOVER = np.array([0.0, 0.0, 2.0, 0, 0, 0, 1, 0, 0, 0, 0, 0, 0.0])


def plant_psi(psi0: np.ndarray, d: np.ndarray) -> np.ndarray:
    """A UAV acceleration d enters f_Psi as the target's acceleration with the opposite sign."""
    out = np.array(psi0, dtype=float)
    out[IP_A] -= d
    return out


def observer(params, tau=0.5, max_m_s2=3.0, max_gap_s=0.05):
    return DisturbanceObserver(params, 0.1, tau, max_m_s2, max_gap_s)


def run_open_loop(obs, params, seconds, visible=lambda t: True, d=D_TRUE, noise=0.0, seed=0):
    """The observer beside a plant that hovers-ish on a fixed command, d added; returns d_N per step."""
    rng = np.random.default_rng(seed)
    plant = ActivePerceptionModel(params, DT)
    x = consistent_image_state(HOVER, params)
    u = np.array([9.81, 0.0, 0.0, 0.0, 0.0])
    psi0 = np.zeros(NP)
    out = []
    for k in range(int(seconds / DT)):
        t = k * DT
        meas = x.copy()
        meas[IX_V] += noise * rng.standard_normal(3)
        out.append(obs.update(t, meas, visible(t)).copy())
        obs.applied(u, psi0)
        x = np.asarray(plant.F(x, u, plant_psi(psi0, d))).ravel()
    return np.array(out)


def test_the_observer_finds_an_unmodelled_acceleration(params):
    d = run_open_loop(observer(params, tau=0.5), params, 4.0)
    assert np.allclose(d[-1], D_TRUE, atol=0.02), d[-1]
    # a first-order low-pass: after one time constant ~63 % of the way there
    k = int(0.5 / DT)
    assert np.all(np.abs(d[k] - (1 - np.exp(-1.0)) * D_TRUE) < 0.1 * np.abs(D_TRUE) + 0.02), d[k]


def test_velocity_noise_is_filtered_not_differentiated(params):
    # 5 cm/s of velocity noise: differentiated at 10 ms it would be ~7 m/s^2
    d = run_open_loop(observer(params, tau=1.0), params, 8.0, noise=0.05)
    late = d[int(5.0 / DT):]
    assert np.all(np.abs(late.mean(axis=0) - D_TRUE) < 0.1), late.mean(axis=0)
    assert np.all(late.std(axis=0) < 0.15), late.std(axis=0)


def test_held_while_the_target_is_unseen_and_capped(params):
    d = run_open_loop(observer(params, tau=0.3), params, 4.0, visible=lambda t: t < 2.0)
    assert np.allclose(d[int(1.99 / DT)], d[-1])  # no update while the state is only predicted
    capped = run_open_loop(observer(params, tau=0.3, max_m_s2=0.5), params, 3.0)
    assert np.allclose(np.abs(capped[-1]), [0.5, 0.5, 0.4], atol=1e-3)  # |D_TRUE| capped per axis


def test_a_gap_holds_it_and_a_non_finite_state_forgets_it(params):
    obs = observer(params, tau=0.3)
    run_open_loop(obs, params, 2.0)
    d = obs.d_N.copy()
    assert np.linalg.norm(d) > 1.0
    x = consistent_image_state(HOVER, params)
    obs.applied(np.array([9.81, 0.0, 0.0, 0.0, 0.0]), np.zeros(NP))
    assert np.array_equal(obs.update(10.0, x, True), d)  # 8 s after the last step: no velocity difference
    bad = x.copy()
    bad[IX_V.start] = np.nan
    assert np.all(obs.update(20.0, bad, True) == 0.0)
    assert np.all(np.isfinite(obs.apply(np.zeros((3, NP)))))


def test_apply_moves_the_estimate_into_the_targets_acceleration(params):
    obs = observer(params)
    obs.d_N = np.array([0.5, -0.25, 0.1])
    psi = np.arange(4 * NP, dtype=float).reshape(4, NP)
    out = obs.apply(psi)
    assert np.allclose(out[:, IP_A], psi[:, IP_A] - obs.d_N)
    assert np.allclose(out[:, 3:], psi[:, 3:]) and not np.shares_memory(out, psi)


@pytest.mark.parametrize("enabled", [False, True])
def test_offset_free_tracking_under_drag(vehicle, params, untimed, enabled):
    """A hover reference held against a constant 1.2 m/s^2 push: without the observer the UAV
    settles off its reference (the position cost balances the push), with it on the reference."""
    ref = CircleReference(radius_m=0.0, rate_rad_s=0.0, height_m=2.0)
    cfg = untimed(MPCConfig(disturbance=DisturbanceSettings(enabled=enabled, time_constant_s=0.5)))
    ctl = make_controller("copa", ref, vehicle, cfg=cfg)
    assert (ctl.disturbance is not None) == enabled
    plant = ActivePerceptionModel(params, DT)
    x = consistent_image_state(np.array([0.0, 0.0, 2.0, 0, 0, 0, 1, 0, 0, 0, 0, 0, 0.3]), params)
    d_push = np.array([1.2, -0.8, 0.0])
    xs = []
    for k in range(int(8.0 / DT)):
        t = k * DT
        cmd = ctl.step(Observation(t, x.copy(), True, (UGVMotion(t, 0.0, 0.0, 0.0),)))
        u = np.array([cmd.thrust_m_s2, *cmd.omega_B, cmd.gimbal_rate])
        x = np.asarray(plant.F(x, u, plant_psi(np.zeros(NP), d_push))).ravel()
        xs.append(x)
    p_late = np.array(xs)[int(6.0 / DT):, :3]
    offset = np.linalg.norm(p_late.mean(axis=0) - [0.0, 0.0, 2.0])
    if enabled:
        assert offset < 0.03, offset
        assert np.allclose(cmd.info["disturbance_N_m_s2"][:2], d_push[:2], atol=0.05)
    else:
        assert offset > 0.05, offset  # what the observer is for: the plain MPC settles off
        assert "disturbance_N_m_s2" not in cmd.info


def test_the_shipped_offset_free_config_is_copa_with_the_observer_on():
    from common.config import REPO_ROOT
    from uav_agent.control.config import load_mpc_config

    base = load_mpc_config(REPO_ROOT / "configs/mpc/copa.yaml")
    of = load_mpc_config(REPO_ROOT / "configs/mpc/offset_free/copa.yaml")
    assert of.disturbance.enabled and not base.disturbance.enabled
    assert of.model_copy(update={"disturbance": base.disturbance}) == base  # nothing else drifted apart
