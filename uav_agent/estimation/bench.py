"""Timing of the relative-state estimator for ``copa bench`` (no simulator: the robot's package).

``bench_estimator(n)`` flies a scripted truth with the model itself (``ActivePerceptionModel``
RK4 at 100 Hz: level hover 0.5 m off and 2 m above a UGV that turns back and forth in place, the
UAV yawing and the gimbal tilting back and forth),
feeds the estimator as the pipeline would at 100 Hz (predict, autopilot attitude and rates,
gimbal reading) plus a tag pose captured 50 ms earlier in every cycle (30-80 ms is the camera's
latency; a pose every cycle gives n timed samples), and times one predict + one tag update per
cycle on one core. ``pose_from_state`` makes a noisy ``BundlePose`` from a true state (shared
with the tests).

``python -m uav_agent.estimation.bench --n 2000`` prints the JSON.
"""

from __future__ import annotations

import argparse
import json
import math
import time
from collections.abc import Sequence

import numpy as np

from common.config import GRAVITY_M_S2, VehicleConfig, load_vehicle
from common.model import ActivePerceptionModel, ModelParams, target_in_camera_np
from common.rotations import R_C_B, quat_from_yaw, quat_mul, quat_to_rot, so3_exp
from uav_agent.estimation.config import EstimatorConfig, load_estimator_config
from uav_agent.estimation.filter import RelativeStateEstimator
from uav_agent.estimation.functions import euler_velocity_jump
from uav_agent.perception.types import BundlePose

TAG_COV = np.diag([math.radians(1.0) ** 2] * 3 + [0.01 ** 2, 0.01 ** 2, 0.03 ** 2])


def pose_from_state(x: np.ndarray, params: ModelParams, rng: np.random.Generator, stamp_s: float,
                    cov: np.ndarray = TAG_COV) -> BundlePose:
    """The bundle pose a camera sees at state x (13,), with noise drawn from cov (6, 6) in the
    BundlePose convention (R_true = Exp(dphi) R_meas, p_true = p_meas + dp)."""
    R_C_N = R_C_B(float(x[12])) @ quat_to_rot(x[6:10]).T
    p_C = target_in_camera_np(x, params)
    n = rng.multivariate_normal(np.zeros(6), cov)
    R_meas = so3_exp(n[0:3]).T @ R_C_N
    p_meas = p_C - n[3:6]
    uv = (params.fx_px * p_meas[0] / p_meas[2], params.fy_px * p_meas[1] / p_meas[2])
    return BundlePose(stamp_s=stamp_s, R_C_N=R_meas, p_N_in_C=p_meas, cov=cov, uv_px=uv, tag_ids=(0, 1, 2),
                      n_corners=12, reprojection_error_px=0.3)


def _truth(params: ModelParams, n: int, dt: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(x (n+1, 13), u (n, 5), psi (n, 6)): the model from hover at p = (0.5, 0, 2) m (bounded:
    level, so the UAV holds its place in W; in N it circles as the UGV turns)."""
    t = np.arange(n) * dt
    u = np.zeros((n, 5))
    u[:, 0] = GRAVITY_M_S2  # level hover: the UAV stays put in W while N turns under it
    u[:, 3] = 0.2 * np.cos(0.8 * t)  # yaw back and forth
    u[:, 4] = 0.05 * np.cos(0.7 * t)  # gimbal back and forth
    psi = np.zeros((n, 6))
    psi[:, 5] = 0.3 * np.sin(0.5 * t)
    F = ActivePerceptionModel(params, dt).F
    xs = np.zeros((n + 1, 13))
    xs[0, 0:3] = [0.5, 0.0, 2.0]
    xs[0, 6] = 1.0
    xs[0, 12] = -0.2
    for k in range(n):
        x = xs[k].copy()
        if k:  # N's angular acceleration, which f_Psi omits: without it the "hover" spirals out in N
            x[3:6] = euler_velocity_jump(x[0:3], x[3:6], psi[k, 3:6] - psi[k - 1, 3:6])[0]
        xs[k + 1] = np.asarray(F(x, u[k], psi[k])).ravel()
    return xs, u, psi


def bench_estimator(n: int = 2000, *, cfg: EstimatorConfig | None = None, vehicle: VehicleConfig | None = None,
                    latency_s: float = 0.05, pin: bool = True, seed: int = 0) -> dict:
    """Time one predict + one tag update (ms) over n cycles at 100 Hz, pinned to one core.

    Returns {'p50', 'p99', 'n'} (predict + update_tag) plus 'cycle_p50' / 'cycle_p99' (the whole
    cycle: predict, attitude, gimbal, tag, estimate), 'cpu' (the core, or None) and 'status'
    (the estimator's at the end). The first 50 cycles (start-up) are not counted."""
    from uav_agent.control.bench import pin_to_one_core

    cpu = pin_to_one_core() if pin else None
    vehicle = vehicle or load_vehicle()
    cfg = cfg or load_estimator_config()
    params = ModelParams.from_config(vehicle.camera, vehicle.gimbal)
    dt = 0.01
    skip = 50
    lag = int(round(latency_s / dt))
    xs, us, psis = _truth(params, n + skip + lag, dt)
    rng = np.random.default_rng(seed)
    est = RelativeStateEstimator(cfg, vehicle)
    ugv_yaw = np.concatenate([[0.0], np.cumsum(psis[:, 5]) * dt])
    tp, tc = [], []
    for k in range(1, n + skip + lag + 1):
        t = k * dt
        x = xs[k]
        q_W_B = quat_mul(quat_from_yaw(ugv_yaw[k]), x[6:10])
        pose = pose_from_state(xs[k - lag], params, rng, (k - lag) * dt + 0.003) if k >= lag else None
        c0 = time.perf_counter()
        est.predict(t, us[k - 1], psis[k - 1])
        c1 = time.perf_counter()
        est.update_attitude(t, q_W_B, np.zeros(3))
        est.update_gimbal(t, float(x[12]))
        c2 = time.perf_counter()
        if pose is not None:
            est.update_tag(pose)
        c3 = time.perf_counter()
        est.estimate()
        c4 = time.perf_counter()
        if k > skip + lag:
            tp.append((c1 - c0 + c3 - c2) * 1e3)
            tc.append((c4 - c0) * 1e3)
    e = est.estimate()
    return {"p50": float(np.percentile(tp, 50)), "p99": float(np.percentile(tp, 99)), "n": len(tp),
            "cycle_p50": float(np.percentile(tc, 50)), "cycle_p99": float(np.percentile(tc, 99)),
            "cpu": cpu, "status": e.status.value,
            "position_error_m": float(np.linalg.norm(e.x[0:3] - xs[n + skip + lag][0:3]))}


def main(argv: Sequence[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description="Time the relative-state estimator (one predict + one tag update).")
    ap.add_argument("--n", type=int, default=2000, help="timed cycles at 100 Hz (default 2000)")
    ap.add_argument("--no-pin", action="store_true", help="do not pin the process to one core")
    a = ap.parse_args(argv)
    print(json.dumps(bench_estimator(a.n, pin=not a.no_pin), indent=2))


if __name__ == "__main__":
    main()
