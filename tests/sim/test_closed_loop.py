import numpy as np
import pytest

from common.config import parse_config
from common.interfaces import Command
from sim.closed_loop import run_trial
from sim.metrics import TrialExit, Outcome
from sim.scenario import Scenario


class HoverController:
    """The trivial controller that defines the contract: hover thrust, zero rates, gimbal still."""

    name = "hover"

    def __init__(self, thrust_m_s2: float = 9.81):
        self.thrust = thrust_m_s2
        self.calls = 0
        self.reset_at = None

    def reset(self, t_s: float) -> None:
        self.reset_at = t_s

    def step(self, obs) -> Command:
        self.calls += 1
        assert obs.x_rel.shape == (13,)
        return Command(self.thrust, np.zeros(3), 0.0, status="ok")


def scenario(duration=2.0, speed=0.0, yaw_rate=0.0, reference=None, **initial):
    return parse_config(
        {
            "name": "test",
            "duration_s": duration,
            "seed": 5,
            "ugv_motion": {"kind": "scripted", "commands": [{"t_s": 0.0, "speed_m_s": speed, "yaw_rate_rad_s": yaw_rate}]},
            "reference": reference or {"kind": "circle", "radius_m": 1.0, "rate_rad_s": 0.0, "height_m": 2.0},
            "initial": initial,
        },
        Scenario,
    )


def test_hover_controller_stays_near_its_start(vehicle, sim_cfg):
    ctrl = HoverController()
    seen = []
    r = run_trial(scenario(), lambda ref: (seen.append(ref), ctrl)[1], vehicle, sim_cfg)
    assert r.exit_status is TrialExit.COMPLETED and r.metrics.outcome is Outcome.SUCCESS
    assert ctrl.reset_at == 0.0 and ctrl.calls == 200 and r.status_counts == {"ok": 200}
    assert len(seen) == 1 and np.allclose(seen[0].sample(0.0)[0], [[1.0, 0.0, 2.0]])
    s = r.series
    assert s["t"].shape == (201,) and s["p_B_in_N"].shape == (201, 3) and s["x_meas"].shape == (201, 13)
    assert np.max(np.linalg.norm(s["p_B_in_N"] - [1.0, 0.0, 2.0], axis=1)) < 0.02
    assert r.metrics.rmse_m < 0.02 and r.metrics.visibility_rate == 1.0
    assert r.metrics.max_speed_m_s < 0.05
    assert np.all(s["visible"]) and np.allclose(s["ugv_v_x"], 0.0)
    # the controller saw noisy truth, close to it
    assert np.max(np.abs(s["x_meas"][:-1, :3] - s["p_B_in_N"][:-1])) < 0.15
    assert r.timing["controller_ms_p50"] >= 0 and r.timing["plant_ms_mean"] > 0
    assert s["encoder_ticks"].shape == (100, 3)


def test_same_seed_same_trial(vehicle, sim_cfg):
    a = run_trial(scenario(1.0), HoverController(), vehicle, sim_cfg)
    b = run_trial(scenario(1.0), HoverController(), vehicle, sim_cfg)
    assert np.array_equal(a.series["x_meas"], b.series["x_meas"], equal_nan=True)


def test_ugv_driving_away_ends_out_of_range(vehicle, sim_cfg):
    r = run_trial(scenario(10.0, speed=5.0), HoverController(), vehicle, sim_cfg, record=False)
    assert r.exit_status is TrialExit.OUT_OF_RANGE and r.metrics.outcome is Outcome.OUT_OF_RANGE
    assert r.metrics.duration_s < 5.0
    assert "x_meas" not in r.series and r.series["u_I"].shape == r.series["t"].shape
    assert r.metrics.max_horizontal_distance_m > sim_cfg.limits.out_of_range_m


def test_falling_ends_crashed(vehicle, sim_cfg):
    r = run_trial(scenario(3.0), HoverController(thrust_m_s2=0.0), vehicle, sim_cfg)
    assert r.exit_status is TrialExit.CRASHED and r.metrics.outcome is Outcome.FAILED


class Raising(HoverController):
    def step(self, obs):
        if obs.t_s > 0.5:
            raise RuntimeError("boom")
        return super().step(obs)


class NaNs(HoverController):
    def step(self, obs):
        return Command(float("nan"), np.full(3, np.nan), float("nan"), status="bad")


def test_controller_failures_are_contained(vehicle, sim_cfg):
    r = run_trial(scenario(), Raising(), vehicle, sim_cfg)
    assert r.exit_status is TrialExit.CONTROLLER_ERROR and "boom" in r.error
    assert r.metrics.duration_s == pytest.approx(0.51)
    r = run_trial(scenario(0.5), NaNs(), vehicle, sim_cfg)
    assert r.exit_status is TrialExit.COMPLETED  # the plants hold hover on a non-finite command
    assert r.status_counts == {"bad+nonfinite": 50}


class MotionRecorder(HoverController):
    """Hover, and keep the newest UGV-motion message of each Observation."""

    def __init__(self):
        super().__init__()
        self.seen = []

    def step(self, obs) -> Command:
        self.seen.append((obs.t_s, obs.ugv_history[-1]))
        return super().step(obs)


def test_odometry_source_feeds_the_ugv_agents_estimate(vehicle, sim_cfg):
    from sim.config import load_sim_config

    cfg = load_sim_config(ugv_motion_source="odometry")
    assert cfg.ugv_motion.source == "odometry" and sim_cfg.ugv_motion.source == "truth"
    sc = parse_config({
        "name": "odo", "duration_s": 3.0, "seed": 5,
        "ugv_motion": {"kind": "scripted", "commands": [
            {"t_s": 0.0, "speed_m_s": 2.0, "yaw_rate_rad_s": 0.0},
            {"t_s": 1.0, "speed_m_s": 4.0, "yaw_rate_rad_s": 0.5}]},
        "reference": {"kind": "circle", "radius_m": 1.0, "rate_rad_s": 0.0, "height_m": 2.0},
        "initial": {"ugv_speed_m_s": 2.0},
    }, Scenario)
    rec = MotionRecorder()
    r = run_trial(sc, rec, vehicle, cfg)
    assert r.exit_status is TrialExit.COMPLETED
    t_obs = np.array([t for t, _ in rec.seen])
    msgs = [m for _, m in rec.seen]
    stamps = np.array([m.stamp_s for m in msgs])
    # warm at t = 0 thanks to the pre-roll: the initial speed, no acceleration
    assert msgs[0].stamp_s == pytest.approx(0.0) and msgs[0].v_x == pytest.approx(2.0, abs=0.05)
    assert abs(msgs[0].a_x) < 0.1
    # every message is an estimate of an encoder reading, delivered after the latency
    reading_stamps = np.concatenate([[0.0], r.series["encoder_ticks"][:, 0]])
    assert np.all(np.min(np.abs(stamps[:, None] - reading_stamps[None, :]), axis=1) < 1e-9)
    latency = cfg.ugv_motion.latency_s
    sent = stamps > 0.0  # the first message (stamp 0) is delivered at once
    assert np.all(t_obs[sent] - stamps[sent] >= latency - 1e-9) and np.all(t_obs - stamps <= latency + 0.02 + 1e-9)
    # against the truth at the message stamps: close, and a_x lags the step at t = 1 s (a causal filter)
    s = r.series
    i = np.searchsorted(s["t"], stamps - 1e-9)
    a_est = np.array([m.a_x for m in msgs])
    w_est = np.array([m.omega_z for m in msgs])
    late = stamps > 1.6
    assert np.sqrt(np.mean((w_est[late] - s["ugv_omega_z"][i[late]]) ** 2)) < 0.05
    assert np.sqrt(np.mean((a_est[stamps > 0.5] - s["ugv_a_x"][i[stamps > 0.5]]) ** 2)) < 0.6
    rising = (stamps > 1.0) & (stamps <= 1.1) & (s["ugv_a_x"][i] > 2.0)
    assert rising.sum() >= 4 and np.all(a_est[rising] < s["ugv_a_x"][i[rising]] - 1.0)
    # the truth source follows the truth at once (noise only)
    rec_t = MotionRecorder()
    run_trial(sc, rec_t, vehicle, sim_cfg)
    a_src = np.array([m.a_x for _, m in rec_t.seen])
    stamps_t = np.array([m.stamp_s for _, m in rec_t.seen])
    j = np.searchsorted(s["t"], stamps_t - 1e-9)
    rising_t = (stamps_t > 1.0) & (stamps_t <= 1.1) & (s["ugv_a_x"][j] > 2.0)
    assert rising_t.sum() >= 4 and np.all(np.abs(a_src[rising_t] - s["ugv_a_x"][j[rising_t]]) < 0.5)


def test_the_scenarios_grip_option_reaches_the_ugv_plant(vehicle, sim_cfg):
    """At 6 m/s a 0.8 rad/s command is cut to 0.5 rad/s by the default grip; off, it is flown."""
    rates = {}
    for limit in (3.0, None):
        sc = scenario(1.5, speed=6.0, yaw_rate=0.8, ugv_speed_m_s=6.0)
        sc = sc.model_copy(update={"ugv_motion": sc.ugv_motion.model_copy(update={"lateral_accel_limit_m_s2": limit})})
        rates[limit] = run_trial(sc, HoverController(), vehicle, sim_cfg).series["ugv_omega_z"]
    assert np.max(rates[3.0]) == pytest.approx(0.5, rel=1e-6)
    assert np.max(rates[None]) > 0.75
