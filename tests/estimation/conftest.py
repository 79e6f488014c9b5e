"""Truth and measurements for the estimator tests.

``trial`` (session): 20 s of the simulator's closed loop (RotorPy UAV with its rate loop and motor
lag, UGV, gimbal servo) flown by COPA on today's truth-plus-noise observations: the circle demo
(UGV starts at 3 s, turns at 0.5 rad/s from 10 s, speeds up at 16 s). It gives the truth of B in
N, the commands, the measured body rates and the UGV's motion at 100 Hz.

``feed(trial, ...)`` plays it into a ``RelativeStateEstimator`` as the UAV would see it: 100 Hz
predicts with the commands and Psi from 50 Hz noisy UGV messages (20 ms late), the autopilot's
attitude and rates and the gimbal reading at 100 Hz, and 30 Hz tag poses (capture times not on
the 10 ms grid, truth interpolated there) with noise drawn from their stated covariance,
delivered after the camera latency (30-80 ms).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import pytest

from common.config import load_vehicle
from common.model import ModelParams, target_motion_from_primitives
from common.rotations import R_C_B, quat_from_yaw, quat_mul, quat_to_rot, rot_to_quat, so3_exp, so3_log
from uav_agent.estimation import EstimatorConfig, RelativeStateEstimator, load_estimator_config
from uav_agent.estimation.bench import pose_from_state
from uav_agent.perception.types import BundlePose

TAG_HZ = 30.0
TAG_SIGMA_ATT_RAD = math.radians(1.0)
TAG_SIGMA_XY_M = 0.01   # across the optical axis, in C
TAG_SIGMA_Z_M = 0.03    # along it (depth is the weak direction of a PnP)
ATT_SIGMA_RAD = math.radians(0.3)
RATE_SIGMA_RAD_S = 0.01
GIMBAL_SIGMA_RAD = math.radians(0.2)
UGV_SIGMA = (0.02, 0.1, 0.01)  # v_x m/s, a_x m/s^2, omega_z rad/s (as configs/sim.yaml)
UGV_LATENCY_S = 0.02


@pytest.fixture(scope="session")
def vehicle():
    return load_vehicle()


@pytest.fixture(scope="session")
def params(vehicle):
    return ModelParams.from_config(vehicle.camera, vehicle.gimbal)


@pytest.fixture(scope="session")
def est_cfg():
    return load_estimator_config()


@pytest.fixture(scope="session")
def trial(vehicle):
    from experiments.trial import controller_factory
    from sim.closed_loop import run_trial
    from sim.config import load_sim_config
    from sim.scenario import load_scenario

    scenario = load_scenario("scenarios/circle_demo.yaml").model_copy(update={"duration_s": 20.0})
    r = run_trial(scenario, controller_factory("copa", vehicle), vehicle, load_sim_config(), record=True)
    assert r.exit_status.value == "completed"
    return r.series


def tag_cov() -> np.ndarray:
    return np.diag([TAG_SIGMA_ATT_RAD ** 2] * 3 + [TAG_SIGMA_XY_M ** 2] * 2 + [TAG_SIGMA_Z_M ** 2])


def truth_at(s: dict, t: float) -> tuple[np.ndarray, np.ndarray, float]:
    """(p_B_in_N, R_N_B, theta) at t by linear interpolation (rotation along the geodesic)."""
    dt = float(s["t"][1] - s["t"][0])
    k = min(int(t / dt), len(s["t"]) - 2)
    a = (t - s["t"][k]) / dt
    p = (1 - a) * s["p_B_in_N"][k] + a * s["p_B_in_N"][k + 1]
    R0, R1 = quat_to_rot(s["q_N_B"][k]), quat_to_rot(s["q_N_B"][k + 1])
    R = so3_exp(a * so3_log(R1 @ R0.T)) @ R0
    th = (1 - a) * s["gimbal_angle"][k] + a * s["gimbal_angle"][k + 1]
    return p, R, float(th)


def synth_pose(s, t, params, rng, cov=None, offset_N=None, yaw_error_rad=0.0) -> BundlePose:
    """The bundle pose a camera captured at t: truth in C plus noise drawn from cov (the
    BundlePose convention), optionally moved by offset_N (m) or turned by a yaw error (rad)."""
    p, R_N_B, th = truth_at(s, t)
    if offset_N is not None:
        p = p + offset_N
    if yaw_error_rad:
        R_N_B = so3_exp([0.0, 0.0, yaw_error_rad]) @ R_N_B
    x = np.zeros(13)
    x[0:3], x[6:10], x[12] = p, rot_to_quat(R_N_B), th
    return pose_from_state(x, params, rng, t, tag_cov() if cov is None else cov)


def pose_to_p_B_in_N(pose: BundlePose, theta: float, params) -> np.ndarray:
    """The raw pose inverted through the (true) gimbal angle: what one frame alone says."""
    Rcb = R_C_B(theta)
    return -pose.R_C_N.T @ (pose.p_N_in_C + Rcb @ np.asarray(params.p_C_in_B))


@dataclass
class FeedLog:
    t: np.ndarray
    x: np.ndarray             # (K, 13) estimates
    sigma: np.ndarray         # (K, ne) sqrt of the covariance diagonal
    status: list
    visible: np.ndarray
    since: np.ndarray
    truth_p: np.ndarray       # (K, 3)
    truth_q: np.ndarray       # (K, 4)
    truth_theta: np.ndarray
    raw_err: list = field(default_factory=list)  # per delivered pose: |p from the pose - truth|
    counters: object = None
    estimator: object = None
    last_estimate: object = None

    def pos_err(self) -> np.ndarray:
        return np.linalg.norm(self.x[:, 0:3] - self.truth_p, axis=1)

    def yaw_err_rad(self) -> np.ndarray:
        out = []
        for q_est, q_true in zip(self.x[:, 6:10], self.truth_q):
            out.append(so3_log(quat_to_rot(q_est) @ quat_to_rot(q_true).T)[2])
        return np.abs(np.array(out))


def feed(s, vehicle, params, cfg: EstimatorConfig | None = None, *, seed=0, t_end=None, latency=(0.03, 0.08),
         at_arrival=False, dropout=None, tags_until=None, outliers=(), measured_rates=True,
         pose_hook=None, gimbal_hook=None, estimator=None, bad_inputs=(), world_yaw_rad=0.0) -> FeedLog:
    """Play trial series s into an estimator (see the module docstring).

    latency: (lo, hi) s, uniform per frame; at_arrival: stamp poses with their arrival time (no
    latency compensation); dropout: (t0, t1) no frames captured; tags_until: no frames after;
    outliers: capture times whose pose is moved 1 m along x_N; pose_hook(t, pose) -> pose | None
    may replace a pose; gimbal_hook(t, angle) -> angle a gimbal reading; bad_inputs: cycle times whose predict gets NaN inputs; world_yaw_rad:
    the autopilot's world frame turned by this yaw (its yaw says nothing about N)."""
    cfg = cfg or load_estimator_config()
    est = estimator or RelativeStateEstimator(cfg, vehicle)
    rng = np.random.default_rng(seed)
    T = s["t"]
    dt = float(T[1] - T[0])
    K = len(T) - 1 if t_end is None else int(round(t_end / dt))
    cap_times = np.arange(0.0137, T[K] - 0.1, 1.0 / TAG_HZ)
    frames = []  # (arrival, pose)
    for tc in cap_times:
        if dropout is not None and dropout[0] <= tc < dropout[1]:
            continue
        if tags_until is not None and tc > tags_until:
            continue
        off = np.array([1.0, 0.0, 0.0]) if any(abs(tc - to) < 1e-9 for to in outliers) else None
        pose = synth_pose(s, tc, params, rng, offset_N=off)
        if pose_hook is not None:
            pose = pose_hook(tc, pose)
            if pose is None:
                continue
        frames.append((tc + rng.uniform(*latency), pose))
    frames.sort(key=lambda f: f[0])
    fi = 0
    ugv_msgs = []
    psi = np.zeros(6)
    log = FeedLog(T[1:K + 1], np.zeros((K, 13)), np.zeros((K, est.ne)), [], np.zeros(K, bool), np.zeros(K),
                  s["p_B_in_N"][1:K + 1], s["q_N_B"][1:K + 1], s["gimbal_angle"][1:K + 1])
    for k in range(1, K + 1):
        t = T[k]
        # UGV messages at 50 Hz, delivered 20 ms late: Psi is the latest delivered (ZOH)
        if (k - 1) % 2 == 0:
            n = rng.standard_normal(3)
            ugv_msgs.append((T[k - 1] + UGV_LATENCY_S, s["ugv_v_x"][k - 1] + UGV_SIGMA[0] * n[0],
                             s["ugv_a_x"][k - 1] + UGV_SIGMA[1] * n[1], s["ugv_omega_z"][k - 1] + UGV_SIGMA[2] * n[2]))
        dl = [m for m in ugv_msgs if m[0] <= T[k - 1] + 1e-9]
        if dl:
            psi = target_motion_from_primitives(*dl[-1][1:])
        u = np.array([s["cmd_thrust"][k - 1], *s["cmd_omega"][k - 1], s["cmd_gimbal_rate"][k - 1]])
        if any(abs(t - tb) < 1e-9 for tb in bad_inputs):
            u = np.full(5, np.nan)
        est.predict(t, u, psi)
        q_W_B = quat_mul(quat_from_yaw(s["ugv_yaw"][k] + world_yaw_rad), s["q_N_B"][k])
        q_W_B = quat_mul(q_W_B, np.concatenate([[1.0], 0.5 * ATT_SIGMA_RAD * rng.standard_normal(3)]))
        omega = s["omega_B"][k] + RATE_SIGMA_RAD_S * rng.standard_normal(3)
        est.update_attitude(t, q_W_B / np.linalg.norm(q_W_B), omega if measured_rates else None)
        angle = s["gimbal_angle"][k] + GIMBAL_SIGMA_RAD * rng.standard_normal()
        est.update_gimbal(t, angle if gimbal_hook is None else gimbal_hook(t, angle))
        while fi < len(frames) and frames[fi][0] <= t + 1e-9:
            arrival, pose = frames[fi]
            fi += 1
            if at_arrival:
                pose = BundlePose(stamp_s=t, R_C_N=pose.R_C_N, p_N_in_C=pose.p_N_in_C, cov=pose.cov,
                                  uv_px=pose.uv_px, tag_ids=pose.tag_ids, n_corners=pose.n_corners,
                                  reprojection_error_px=pose.reprojection_error_px)
            if np.all(np.isfinite(pose.p_N_in_C)) and np.all(np.isfinite(pose.R_C_N)):
                p_true, _, th = truth_at(s, pose.stamp_s if not at_arrival else arrival)
                log.raw_err.append(np.linalg.norm(pose_to_p_B_in_N(pose, th, params) - truth_at(s, pose.stamp_s)[0])
                                   if not at_arrival else np.nan)
            est.update_tag(pose)
        e = est.estimate()
        assert np.all(np.isfinite(e.x)) and np.all(np.isfinite(e.P))
        i = k - 1
        log.x[i] = e.x
        log.sigma[i] = np.sqrt(np.clip(np.diag(e.P), 0, None))
        log.status.append(e.status)
        log.visible[i] = e.target_visible
        log.since[i] = e.time_since_seen_s
        log.last_estimate = e
    log.counters = log.last_estimate.counters
    log.estimator = est
    return log


@pytest.fixture(scope="session")
def feeder(trial, vehicle, params):
    """feed(trial, ...) with the session's trial."""
    def run(**kw):
        return feed(trial, vehicle, params, **kw)
    return run


@pytest.fixture(scope="session")
def harness(trial, vehicle, params):
    """The helpers of this module for tests (conftest is not importable under importlib mode)."""
    from types import SimpleNamespace

    return SimpleNamespace(feed=feed, synth_pose=synth_pose, truth_at=truth_at, tag_cov=tag_cov,
                           trial=trial, vehicle=vehicle, params=params)
