"""One closed-loop trial: plants + sensors + a controller at the controller rate (100 Hz).

Each controller period k (t = k / controller_hz):

1. truth: the relative state of B in N from the world truth (``sim.sensors.relative_truth``);
   recorded; the trial ends if a state is non-finite (NONFINITE), the UAV is below the minimum
   height (CRASHED), the horizontal UAV-UGV distance exceeds the limit (OUT_OF_RANGE) or t reached
   the duration (COMPLETED);
2. the UGV-motion message (every controller_hz / ugv_motion_hz periods: truth + noise, or the UGV
   agent's odometry estimate from the wheel encoders, ``ugv_motion.source``) and the Observation;
3. ``controller.step(obs) -> Command`` (timed; an exception ends the trial: CONTROLLER_ERROR);
4. the plants over the period in physics steps: UGV (scenario command schedule), gimbal servo
   (rate command), quadrotor (thrust + body rates through rotorpy's rate loop); the wheel
   encoders are read at the UGV-motion rate.

Every loop is bounded by the duration; nothing here waits on wall-clock time.
"""

from __future__ import annotations

import math
import time
from collections import Counter
from dataclasses import dataclass, field
from typing import Callable, Union

import numpy as np

from common.camera import Camera
from common.config import VehicleConfig
from common.interfaces import Command, Controller
from common.model import IX_P, IX_Q, IX_THETA, IX_UI, IX_V, IX_VI, NX, ModelParams
from common.reference import Reference
from sim.config import SimConfig
from sim.gimbal import GimbalServo
from sim.metrics import ExitStatus, TrialMetrics, compute_metrics
from sim.quadrotor import QuadrotorPlant
from sim.scenario import Scenario, initial_state, ugv_command_at
from sim.sensors import OdometryMotionSource, Sensors, relative_truth
from sim.ugv import UGVPlant, WheelEncoders

ControllerFactory = Callable[[Reference], Controller]


@dataclass
class TrialResult:
    """What a trial produced.

    series (K samples, one per controller period, the last one the state the trial ended in).
    Always: ``t`` (K,) s; ``p_rel``, ``v_rel`` (K, 3) truth of B in N; ``q_rel`` (K, 4) wxyz;
    ``p_ref``, ``v_ref`` (K, 3); ``u_I``, ``v_I`` (K,) truth projection (px); ``visible`` (K,);
    ``theta`` (K,) gimbal angle; ``speed``, ``accel``, ``horizontal_distance`` (K,).
    With record=True also: ``x_meas`` (K, 13) what the controller saw; ``meas_visible`` (K,);
    ``cmd_thrust`` (K,) m/s^2, ``cmd_omega`` (K, 3) rad/s, ``cmd_gimbal_rate`` (K,) rad/s (the
    command issued at that sample, NaN on the last); ``omega_B`` (K, 3) actual body rates;
    ``p_uav_W``, ``v_uav_W`` (K, 3); ``p_ugv_W`` (K, 3); ``ugv_yaw``, ``ugv_v_x``, ``ugv_a_x``,
    ``ugv_omega_z`` (K,); ``encoder_ticks`` (M, 3) [stamp_s, left, right]. ``speed`` is |v| and
    ``accel`` |dv/dt| over the preceding period, UAV in W (m/s, m/s^2).
    timing: controller_ms_p50/p99/max, plant_ms_mean/p50 (plants + sensors per period), wall_s.
    """

    scenario: str
    controller: str
    exit_status: ExitStatus
    metrics: TrialMetrics
    status_counts: dict[str, int]
    timing: dict[str, float]
    series: dict[str, np.ndarray] = field(default_factory=dict)
    error: str | None = None


def _as_controller(obj: Union[Controller, ControllerFactory], reference: Reference) -> Controller:
    if hasattr(obj, "step") and hasattr(obj, "reset"):
        return obj  # already a controller
    if callable(obj):
        return obj(reference)
    raise TypeError("expected a Controller or a factory(reference) -> Controller")


def _finite_command(cmd: Command) -> bool:
    return bool(
        math.isfinite(cmd.thrust_mps2) and np.all(np.isfinite(cmd.omega_B)) and math.isfinite(cmd.gimbal_rate)
    )


def run_trial(
    scenario: Scenario,
    controller_factory_or_controller: Union[Controller, ControllerFactory],
    vehicle: VehicleConfig,
    sim_cfg: SimConfig,
    record: bool = True,
    progress: Callable[[float], None] | None = None,
) -> TrialResult:
    """Run one trial; see the module docstring. ``record=False`` keeps only the series the metrics
    use (see TrialResult) and skips the rest of the recording. ``progress(t_s)``, if given, is
    called once per controller period with the simulated time (for progress bars)."""
    wall0 = time.perf_counter()
    reference = scenario.build_reference()
    ctrl = _as_controller(controller_factory_or_controller, reference)
    streams = scenario.streams()
    params = ModelParams.from_config(vehicle.camera, vehicle.gimbal)
    camera = Camera.from_config(vehicle.camera)
    rates = sim_cfg.rates
    period = rates.controller_period_s
    n_sub = rates.physics_substeps
    dt_phys = rates.physics_dt_s
    motion_every = max(1, int(round(rates.controller_hz / rates.ugv_motion_hz)))
    limits = sim_cfg.limits

    init = initial_state(scenario, vehicle)
    ugv = UGVPlant(vehicle.ugv, init.ugv_position_m, init.ugv_yaw_rad, v0_m_s=init.ugv_speed_m_s)
    encoders = WheelEncoders(vehicle.ugv, sim_cfg.encoders, streams["encoders"])
    quad = QuadrotorPlant(vehicle.quadrotor, sim_cfg.quadrotor, init.p_B_in_W, init.v_B_in_W, init.q_W_B)
    gimbal = GimbalServo(vehicle.gimbal, sim_cfg.gimbal, init.gimbal_angle_rad)
    sensors = Sensors(vehicle, sim_cfg, streams["sensors"])
    odometry = OdometryMotionSource(encoders, ugv.state, sim_cfg) if sim_cfg.ugv_motion.source == "odometry" else None
    schedule = scenario.ugv_schedule()

    n_steps = int(round(scenario.duration_s / period))
    K = n_steps + 1
    t_arr = np.arange(K) * period
    p_ref_all, v_ref_all = reference.sample(t_arr)
    S = {
        "p_rel": np.full((K, 3), np.nan),
        "v_rel": np.full((K, 3), np.nan),
        "q_rel": np.full((K, 4), np.nan),
        "u_I": np.full(K, np.nan),
        "v_I": np.full(K, np.nan),
        "visible": np.zeros(K, dtype=bool),
        "theta": np.full(K, np.nan),
        "speed": np.full(K, np.nan),
        "accel": np.full(K, np.nan),
        "horizontal_distance": np.full(K, np.nan),
    }
    if record:
        S.update(
            {
                "x_meas": np.full((K, NX), np.nan),
                "meas_visible": np.zeros(K, dtype=bool),
                "cmd_thrust": np.full(K, np.nan),
                "cmd_omega": np.full((K, 3), np.nan),
                "cmd_gimbal_rate": np.full(K, np.nan),
                "omega_B": np.full((K, 3), np.nan),
                "p_uav_W": np.full((K, 3), np.nan),
                "v_uav_W": np.full((K, 3), np.nan),
                "p_ugv_W": np.full((K, 3), np.nan),
                "ugv_yaw": np.full(K, np.nan),
                "ugv_v_x": np.full(K, np.nan),
                "ugv_a_x": np.full(K, np.nan),
                "ugv_omega_z": np.full(K, np.nan),
            }
        )
    ticks: list[tuple[float, int, int]] = []
    status_counts: Counter[str] = Counter()
    ctrl_ms: list[float] = []
    plant_ms: list[float] = []
    error: str | None = None
    exit_status = ExitStatus.COMPLETED

    ctrl.reset(0.0)
    v_prev = quad.state.v_B_in_W
    k = 0
    for k in range(K):
        t = t_arr[k]
        if progress is not None:
            progress(float(t))
        qs = quad.state
        us = ugv.state
        if not (qs.is_finite() and math.isfinite(gimbal.angle_rad)):
            exit_status = ExitStatus.NONFINITE
            break
        tr = relative_truth(qs.p_B_in_W, qs.v_B_in_W, qs.q_W_B, us, gimbal.angle_rad, params, camera)
        x = tr.x
        S["p_rel"][k], S["v_rel"][k], S["q_rel"][k] = x[IX_P], x[IX_V], x[IX_Q]
        S["u_I"][k], S["v_I"][k], S["visible"][k], S["theta"][k] = x[IX_UI], x[IX_VI], tr.visible, x[IX_THETA]
        S["speed"][k] = float(np.linalg.norm(qs.v_B_in_W))
        S["accel"][k] = float(np.linalg.norm(qs.v_B_in_W - v_prev) / period) if k else 0.0
        S["horizontal_distance"][k] = tr.horizontal_distance_m
        v_prev = qs.v_B_in_W
        if record:
            S["omega_B"][k], S["p_uav_W"][k], S["v_uav_W"][k] = qs.omega_B, qs.p_B_in_W, qs.v_B_in_W
            S["p_ugv_W"][k], S["ugv_yaw"][k] = us.p_N_in_W, us.yaw_rad
            S["ugv_v_x"][k], S["ugv_a_x"][k], S["ugv_omega_z"][k] = us.v_x, us.a_x, us.omega_z
        if tr.horizontal_distance_m > limits.out_of_range_m:
            exit_status = ExitStatus.OUT_OF_RANGE
            break
        if qs.p_B_in_W[2] < limits.min_height_m:
            exit_status = ExitStatus.CRASHED
            break
        if k == n_steps:
            break

        p0 = time.perf_counter()
        if k % motion_every == 0:
            if odometry is None:
                sensors.sample_ugv(us)
            else:  # the estimate from the encoder reading taken at t
                sensors.send_ugv(odometry.latest)
        obs = sensors.observe(t, tr)
        p1 = time.perf_counter()
        try:
            cmd = ctrl.step(obs)
        except Exception as exc:  # noqa: BLE001 - any controller failure ends this trial only
            error = f"{type(exc).__name__}: {exc}"
            exit_status = ExitStatus.CONTROLLER_ERROR
            break
        p2 = time.perf_counter()
        ctrl_ms.append((p2 - p1) * 1e3)
        status_counts[cmd.status if _finite_command(cmd) else f"{cmd.status}+nonfinite"] += 1
        if record:
            S["x_meas"][k], S["meas_visible"][k] = obs.x_rel, obs.target_visible
            S["cmd_thrust"][k], S["cmd_omega"][k], S["cmd_gimbal_rate"][k] = (
                cmd.thrust_mps2,
                cmd.omega_B,
                cmd.gimbal_rate,
            )

        ugv.set_command(*ugv_command_at(schedule, t))
        gimbal.set_rate(cmd.gimbal_rate)
        omega_cmd = np.asarray(cmd.omega_B, dtype=float)
        for _ in range(n_sub):
            quad.step(cmd.thrust_mps2, omega_cmd, dt_phys)
            gimbal.step(dt_phys)
            ugv.step(dt_phys)
        if (k + 1) % motion_every == 0:
            r = encoders.read(ugv.state, motion_every * period)
            ticks.append((r.stamp_s, r.left_ticks, r.right_ticks))
            if odometry is not None:
                odometry.update(r)
        plant_ms.append(((time.perf_counter() - p2) + (p1 - p0)) * 1e3)

    # a NONFINITE break leaves sample k unfilled
    n = k if exit_status is ExitStatus.NONFINITE else k + 1
    metrics = compute_metrics(
        t_arr[:n],
        S["p_rel"][:n],
        p_ref_all[:n],
        S["u_I"][:n],
        S["v_I"][:n],
        S["visible"][:n],
        exit_status,
        speed_m_s=S["speed"][:n],
        accel_m_s2=S["accel"][:n],
        horizontal_distance_m=S["horizontal_distance"][:n],
    )
    series = {name: arr[:n] for name, arr in S.items()}
    series["t"] = t_arr[:n]
    series["p_ref"], series["v_ref"] = p_ref_all[:n], v_ref_all[:n]
    if record:
        series["encoder_ticks"] = np.array(ticks, dtype=float).reshape(-1, 3)

    def _pct(a: list[float], q: float) -> float:
        return float(np.percentile(a, q)) if a else math.nan

    timing = {
        "controller_ms_p50": _pct(ctrl_ms, 50),
        "controller_ms_p99": _pct(ctrl_ms, 99),
        "controller_ms_max": float(max(ctrl_ms)) if ctrl_ms else math.nan,
        "plant_ms_mean": float(np.mean(plant_ms)) if plant_ms else math.nan,
        "plant_ms_p50": _pct(plant_ms, 50),
        "wall_s": time.perf_counter() - wall0,
    }
    return TrialResult(
        scenario=scenario.name,
        controller=getattr(ctrl, "name", type(ctrl).__name__),
        exit_status=exit_status,
        metrics=metrics,
        status_counts=dict(status_counts),
        timing=timing,
        series=series,
        error=error,
    )
