"""One closed-loop trial: the plants, the UAV's sensors and the UAV pipeline at the controller rate.

The trial hosts ``uav_agent.pipeline.UAVPipeline`` — the object ``copa uav`` runs on the robot —
around the method's controller, so an experiment measures the code that flies. Each controller
period k (t = k / controller_hz) runs four steps:

1. record (``TrialRecorder.sample``): the relative state of B in N from the world truth
   (``sim.sensors.relative_truth``); the trial ends if a state is non-finite (NONFINITE), the UAV
   is below the minimum height (CRASHED), the horizontal UAV-UGV distance exceeds the limit
   (OUT_OF_RANGE) or t reached the duration (COMPLETED);
2. sense (``TrialSensors.sense``): what reaches the UAV by t is pushed into the pipeline: the
   UGV-motion messages (every controller_hz / ugv_motion_hz periods: truth + noise, or the UGV
   agent's odometry estimate from the wheel encoders, ``ugv_motion.source``, delivered after their
   latency) and, with ``truth`` perception, the measured relative state;
3. control: ``pipeline.step(t) -> Command`` (timed; an exception ends the trial: CONTROLLER_ERROR);
4. plant (``SimWorld.advance``): the plants over the period in physics steps: UGV (scenario
   command schedule), gimbal servo (rate command), quadrotor (thrust + body rates through
   rotorpy's rate loop); the wheel encoders are read at the UGV-motion rate.

Every loop is bounded by the duration; nothing here waits on wall-clock time.

Fault hook (tests): ``run_trial(..., camera_fault=f)`` with ``perception='tags'`` passes every
rendered frame, as it is delivered, through ``f(t_s, frame) -> CameraFrame | None`` (``CameraFault``):
the frame it returns reaches the pipeline (the same one, or an altered one: a covered lens, a
corrupt buffer), None means the frame never arrives (a camera that stalls). Frames withheld this
way are counted in the result's ``counters['sim_camera_frames_withheld']``.

Recording hook (benches): ``run_trial(..., wrap_pipeline=w)`` calls ``w(pipeline)`` once before the
trial and drives what it returns instead (a proxy that times or records the pipeline's calls and
forwards them; ``experiments.bench`` times the UAV agent's control cycle this way).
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
from common.interfaces import Command, Controller, Observation
from common.mathutil import norm
from common.model import IX_P, IX_Q, IX_THETA, IX_UI, IX_V, IX_VI, NX, ModelParams
from common.reference import Reference
from sim.config import SimConfig
from sim.gimbal import GimbalServo
from sim.metrics import TrialExit, TrialMetrics, compute_metrics
from sim.quadrotor import QuadrotorPlant
from sim.scenario import Scenario, initial_state, ugv_command_at
from sim.sensors import AutopilotSensor, OdometryMotionSource, RelativeTruth, Sensors, relative_truth
from sim.ugv import UGVPlant, WheelEncoders
from uav_agent.perception.types import CameraFrame
from uav_agent.pipeline import Perception, UAVPipeline, make_pipeline

ControllerFactory = Callable[[Reference], Controller]
CameraFault = Callable[[float, CameraFrame], Union[CameraFrame, None]]
"""f(t_s, frame) -> the frame to deliver, or None (see the module docstring)."""


@dataclass
class TrialResult:
    """What a trial produced.

    series (K samples, one per controller period, the last one the state the trial ended in).
    Always: ``t`` (K,) s; ``p_B_in_N``, ``v_B_in_N`` (K, 3) truth of B in N; ``q_N_B`` (K, 4) wxyz;
    ``p_ref``, ``v_ref`` (K, 3); ``u_I``, ``v_I`` (K,) truth projection (px); ``visible`` (K,);
    ``gimbal_angle`` (K,) rad; ``speed``, ``accel``, ``horizontal_distance`` (K,).
    With record=True also: ``x_meas`` (K, 13) what the controller saw; ``meas_visible`` (K,);
    ``cmd_thrust`` (K,) m/s^2, ``cmd_omega`` (K, 3) rad/s, ``cmd_gimbal_rate`` (K,) rad/s (the
    command issued at that sample, NaN on the last); ``omega_B`` (K, 3) actual body rates;
    ``p_B_in_W``, ``v_B_in_W`` (K, 3); ``p_N_in_W`` (K, 3); ``ugv_yaw``, ``ugv_v_x``, ``ugv_a_x``,
    ``ugv_omega_z`` (K,); ``encoder_ticks`` (M, 3) [stamp_s, left, right]. ``speed`` is |v| and
    ``accel`` |dv/dt| over the preceding period, UAV in W (m/s, m/s^2).
    timing: controller_ms_p50/p99/max (the pipeline's step), plant_ms_mean/p50 (plants + sensors
    per period), wall_s; setup_s (building the controller, pipeline, world and sensors: the renderer's
    textures) and loop_s (the steps and the metrics) of it. counters: the pipeline's (``PipelineCounters``).
    """

    scenario: str
    controller: str
    exit_status: TrialExit
    metrics: TrialMetrics
    status_counts: dict[str, int]
    timing: dict[str, float]
    series: dict[str, np.ndarray] = field(default_factory=dict)
    error: str | None = None
    counters: dict[str, int] = field(default_factory=dict)


def _as_controller(obj: Union[Controller, ControllerFactory], reference: Reference) -> Controller:
    if hasattr(obj, "step") and hasattr(obj, "reset"):
        return obj  # already a controller
    if callable(obj):
        return obj(reference)
    raise TypeError("expected a Controller or a factory(reference) -> Controller")


def _finite_command(cmd: Command) -> bool:
    return bool(
        math.isfinite(cmd.thrust_m_s2) and bool(np.isfinite(cmd.omega_B).all()) and math.isfinite(cmd.gimbal_rate)
    )


def build_pipeline(controller: Controller, vehicle: VehicleConfig, sim_cfg: SimConfig,
                   perception: Perception | str = Perception.TRUTH, perception_setup=None) -> UAVPipeline:
    """The UAV pipeline around ``controller`` as the simulator hosts it (``tags``: with the
    detector of ``perception_setup`` and the estimator of configs/estimator.yaml)."""
    return make_pipeline(controller, vehicle, perception, sim_cfg.rates.controller_period_s,
                         sim_cfg.ugv_motion.history_s, perception_setup=perception_setup)


class SimWorld:
    """The plants of one trial (UGV with its wheel encoders, quadrotor, gimbal servo) and the
    scenario's UGV command schedule, advanced one controller period at a time."""

    def __init__(self, scenario: Scenario, vehicle: VehicleConfig, sim_cfg: SimConfig, streams: dict):
        init = initial_state(scenario, vehicle)
        self.ugv = UGVPlant(vehicle.ugv, init.ugv_position_m, init.ugv_yaw_rad, v0_m_s=init.ugv_speed_m_s,
                            lateral_accel_limit_m_s2=scenario.ugv_motion.lateral_accel_limit_m_s2)
        self.encoders = WheelEncoders(vehicle.ugv, sim_cfg.encoders, streams["encoders"])
        self.quad = QuadrotorPlant(vehicle.quadrotor, sim_cfg.quadrotor, init.p_B_in_W, init.v_B_in_W, init.q_W_B)
        self.gimbal = GimbalServo(vehicle.gimbal, sim_cfg.gimbal, init.gimbal_angle_rad)
        self.schedule = scenario.ugv_schedule()
        self.params = ModelParams.from_config(vehicle.camera, vehicle.gimbal)
        self.camera = Camera.from_config(vehicle.camera)
        self.n_sub = sim_cfg.rates.physics_substeps
        self.dt_phys = sim_cfg.rates.physics_dt_s

    def finite(self) -> bool:
        return self.quad.state.is_finite() and math.isfinite(self.gimbal.angle_rad)

    def truth(self) -> RelativeTruth:
        qs = self.quad.state
        return relative_truth(qs.p_B_in_W, qs.v_B_in_W, qs.q_W_B, self.ugv.state, self.gimbal.angle_rad,
                              self.params, self.camera)

    def advance(self, cmd: Command, t_s: float) -> None:
        """The plants over one controller period from t_s under ``cmd``."""
        self.ugv.set_command(*ugv_command_at(self.schedule, t_s))
        self.gimbal.set_rate(cmd.gimbal_rate)
        omega_cmd = np.asarray(cmd.omega_B, dtype=float)
        for _ in range(self.n_sub):
            self.quad.step(cmd.thrust_m_s2, omega_cmd, self.dt_phys)
            self.gimbal.step(self.dt_phys)
            self.ugv.step(self.dt_phys)


class TrialSensors:
    """What reaches the UAV: UGV-motion messages (truth + noise, or the UGV agent's odometry on
    the encoders); with ``truth`` perception the measured relative state (``Sensors``); with
    ``tags`` the rendered camera frames (``sim.render``: captured at 30 Hz on controller steps,
    delivered after their latency), the autopilot's attitude and rates and the gimbal's angle
    feedback (``AutopilotSensor``). ``camera_fault``: see the module docstring."""

    def __init__(self, world: SimWorld, vehicle: VehicleConfig, sim_cfg: SimConfig, streams: dict,
                 perception: Perception, perception_setup=None, camera_fault: CameraFault | None = None):
        rates = sim_cfg.rates
        self.motion_every = max(1, int(round(rates.controller_hz / rates.ugv_motion_hz)))
        self.period = rates.controller_period_s
        self.perception = perception
        self.sensors = Sensors(vehicle, sim_cfg, streams["sensors"])
        self.odometry = (OdometryMotionSource(world.encoders, world.ugv.state, sim_cfg)
                         if sim_cfg.ugv_motion.source == "odometry" else None)
        self.ticks: list[tuple[float, int, int]] = []
        self.render_ms: list[float] = []
        self.camera_fault = camera_fault
        self.frames_withheld = 0
        if perception is Perception.TAGS:
            from sim.render import CameraSchedule, FrameDelay
            from sim.render.camera import make_renderer

            self.renderer = make_renderer(perception_setup, sim_cfg, streams["camera"])
            self.schedule = CameraSchedule.from_config(rates, sim_cfg.render)
            self.frames = FrameDelay(self.schedule, streams["camera"])
            self.autopilot = AutopilotSensor(sim_cfg, streams["autopilot"])
            self.p_C_in_B = np.asarray(vehicle.gimbal.p_C_in_B_m, dtype=float)
            self.exposure_s = sim_cfg.render.exposure.exposure_time_s
            self._seq = 0

    def sense(self, k: int, t_s: float, world: SimWorld, truth: RelativeTruth, pipeline: UAVPipeline) -> None:
        if k % self.motion_every == 0:
            if self.odometry is None:
                self.sensors.sample_ugv(world.ugv.state)
            else:  # the estimate from the encoder reading taken at t
                self.sensors.send_ugv(self.odometry.latest)
        for msg in self.sensors.deliver_ugv(t_s):
            pipeline.on_ugv_motion(msg)
        if self.perception is Perception.TRUTH:
            pipeline.on_relative_state(self.sensors.observe(t_s, truth))
        else:
            self._sense_tags(k, t_s, world, pipeline)

    def _sense_tags(self, k: int, t_s: float, world: SimWorld, pipeline: UAVPipeline) -> None:
        from sim.render import world_from_truth

        qs, us, g = world.quad.state, world.ugv.state, world.gimbal
        (t_a, q_W_B, omega_B), (t_g, angle) = self.autopilot.sample(t_s, qs.q_W_B, qs.omega_B, g.angle_rad)
        pipeline.on_attitude(t_a, q_W_B, omega_B)
        pipeline.on_gimbal(t_g, angle)
        if self.schedule.is_capture_step(k):
            r0 = time.perf_counter()
            rw = world_from_truth(t_s, qs.p_B_in_W, qs.v_B_in_W, qs.q_W_B, qs.omega_B, g.angle_rad, g.rate_rad_s,
                                  self.p_C_in_B, us.p_N_in_W, us.yaw_rad, us.v_N_in_W, us.omega_z)
            image = self.renderer.render(rw)
            self.render_ms.append(1e3 * (time.perf_counter() - r0))
            self.frames.push(k, CameraFrame(stamp_s=t_s, image=image, seq=self._seq, source="sim_camera"))
            self._seq += 1
        for _, frame in self.frames.pop_due(k):
            if self.camera_fault is not None:
                frame = self.camera_fault(t_s, frame)
                if frame is None:
                    self.frames_withheld += 1
                    continue
            pipeline.on_frame(frame)

    def after_plant(self, k: int, world: SimWorld) -> None:
        """Read the encoders at the UGV-motion rate (the reading stamped at the period's end)."""
        if (k + 1) % self.motion_every == 0:
            r = world.encoders.read(world.ugv.state, self.motion_every * self.period)
            self.ticks.append((r.stamp_s, r.left_ticks, r.right_ticks))
            if self.odometry is not None:
                self.odometry.update(r)


_ALWAYS = {"p_B_in_N": 3, "v_B_in_N": 3, "q_N_B": 4, "u_I": 0, "v_I": 0, "gimbal_angle": 0, "speed": 0, "accel": 0,
           "horizontal_distance": 0}
_RECORDED = {"x_meas": NX, "cmd_thrust": 0, "cmd_omega": 3, "cmd_gimbal_rate": 0, "omega_B": 3, "p_B_in_W": 3,
             "v_B_in_W": 3, "p_N_in_W": 3, "ugv_yaw": 0, "ugv_v_x": 0, "ugv_a_x": 0, "ugv_omega_z": 0}


class TrialRecorder:
    """The trial's series (see ``TrialResult``), preallocated for K samples."""

    def __init__(self, K: int, period_s: float, record: bool):
        self.record = record
        self.period_s = period_s
        cols = {**_ALWAYS, **(_RECORDED if record else {})}
        self.S = {name: np.full((K, w) if w else K, np.nan) for name, w in cols.items()}
        self.S["visible"] = np.zeros(K, dtype=bool)
        if record:
            self.S["meas_visible"] = np.zeros(K, dtype=bool)
        self._v_prev: np.ndarray | None = None

    def sample(self, k: int, world: SimWorld, truth: RelativeTruth) -> None:
        S, qs, us, x = self.S, world.quad.state, world.ugv.state, truth.x
        S["p_B_in_N"][k], S["v_B_in_N"][k], S["q_N_B"][k] = x[IX_P], x[IX_V], x[IX_Q]
        S["u_I"][k], S["v_I"][k], S["visible"][k], S["gimbal_angle"][k] = x[IX_UI], x[IX_VI], truth.visible, x[IX_THETA]
        S["speed"][k] = norm(qs.v_B_in_W)
        S["accel"][k] = norm(qs.v_B_in_W - self._v_prev) / self.period_s if k else 0.0
        S["horizontal_distance"][k] = truth.horizontal_distance_m
        self._v_prev = qs.v_B_in_W
        if self.record:
            S["omega_B"][k], S["p_B_in_W"][k], S["v_B_in_W"][k] = qs.omega_B, qs.p_B_in_W, qs.v_B_in_W
            S["p_N_in_W"][k], S["ugv_yaw"][k] = us.p_N_in_W, us.yaw_rad
            S["ugv_v_x"][k], S["ugv_a_x"][k], S["ugv_omega_z"][k] = us.v_x, us.a_x, us.omega_z

    def command(self, k: int, obs: Observation | None, cmd: Command) -> None:
        if not self.record:
            return
        S = self.S
        if obs is not None:
            S["x_meas"][k], S["meas_visible"][k] = obs.x_rel, obs.target_visible
        S["cmd_thrust"][k], S["cmd_omega"][k], S["cmd_gimbal_rate"][k] = cmd.thrust_m_s2, cmd.omega_B, cmd.gimbal_rate

    def series(self, n: int) -> dict[str, np.ndarray]:
        return {name: arr[:n] for name, arr in self.S.items()}


def _end_of_trial(world: SimWorld, truth: RelativeTruth, limits) -> TrialExit | None:
    if truth.horizontal_distance_m > limits.out_of_range_m:
        return TrialExit.OUT_OF_RANGE
    if world.quad.state.p_B_in_W[2] < limits.min_height_m:
        return TrialExit.CRASHED
    return None


def run_trial(
    scenario: Scenario,
    controller_factory_or_controller: Union[Controller, ControllerFactory],
    vehicle: VehicleConfig,
    sim_cfg: SimConfig,
    record: bool = True,
    progress: Callable[[float], None] | None = None,
    perception: Perception | str = Perception.TRUTH,
    perception_setup=None,
    camera_fault: CameraFault | None = None,
    wrap_pipeline: Callable[[UAVPipeline], UAVPipeline] | None = None,
) -> TrialResult:
    """Run one trial; see the module docstring. ``record=False`` keeps only the series the metrics
    use (see TrialResult) and skips the rest of the recording. ``progress(t_s)``, if given, is
    called once per controller period with the simulated time (for progress bars).
    ``perception``: 'truth' (the measurement model) or 'tags' (rendered frames, the detector and
    the estimator; ``perception_setup``: a ``uav_agent.perception.setup.PerceptionSetup``,
    default configs/perception.yaml's). ``camera_fault``: a fault on the rendered frames (tags
    perception; see the module docstring). ``wrap_pipeline``: the recording hook (module docstring)."""
    wall0 = time.perf_counter()
    reference = scenario.build_reference()
    ctrl = _as_controller(controller_factory_or_controller, reference)
    perception = Perception(perception)
    if perception is Perception.TAGS and perception_setup is None:
        from uav_agent.perception.setup import load_perception

        perception_setup = load_perception()
    pipeline = build_pipeline(ctrl, vehicle, sim_cfg, perception, perception_setup)
    if wrap_pipeline is not None:
        pipeline = wrap_pipeline(pipeline)
    streams = scenario.streams()
    world = SimWorld(scenario, vehicle, sim_cfg, streams)
    if camera_fault is not None and perception is not Perception.TAGS:
        raise ValueError("camera_fault needs perception='tags' (there are no frames otherwise)")
    sensors = TrialSensors(world, vehicle, sim_cfg, streams, perception, perception_setup, camera_fault)
    period = sim_cfg.rates.controller_period_s
    n_steps = int(round(scenario.duration_s / period))
    K = n_steps + 1
    t_arr = np.arange(K) * period
    p_ref_all, v_ref_all = reference.sample(t_arr)
    rec = TrialRecorder(K, period, record)
    status_counts: Counter[str] = Counter()
    ctrl_ms: list[float] = []
    plant_ms: list[float] = []
    error: str | None = None
    exit_status = TrialExit.COMPLETED

    pipeline.reset(0.0)
    loop0 = time.perf_counter()
    k = 0
    for k in range(K):
        t = t_arr[k]
        if progress is not None:
            progress(float(t))
        if not world.finite():
            exit_status = TrialExit.NONFINITE
            break
        truth = world.truth()
        rec.sample(k, world, truth)
        end = _end_of_trial(world, truth, sim_cfg.limits)
        if end is not None:
            exit_status = end
            break
        if k == n_steps:
            break

        p0 = time.perf_counter()
        sensors.sense(k, t, world, truth, pipeline)
        p1 = time.perf_counter()
        try:
            cmd = pipeline.step(t)
        except Exception as exc:  # noqa: BLE001 - any controller failure ends this trial only
            error = f"{type(exc).__name__}: {exc}"
            exit_status = TrialExit.CONTROLLER_ERROR
            break
        p2 = time.perf_counter()
        ctrl_ms.append((p2 - p1) * 1e3)
        raw = pipeline.last_raw_command or cmd
        status_counts[raw.status if _finite_command(raw) else f"{raw.status}+nonfinite"] += 1
        rec.command(k, pipeline.last_observation, cmd)
        world.advance(cmd, t)
        sensors.after_plant(k, world)
        plant_ms.append(((time.perf_counter() - p2) + (p1 - p0)) * 1e3)

    # a NONFINITE break leaves sample k unfilled
    n = k if exit_status is TrialExit.NONFINITE else k + 1
    S = rec.S
    metrics = compute_metrics(
        t_arr[:n], S["p_B_in_N"][:n], p_ref_all[:n], S["u_I"][:n], S["v_I"][:n], S["visible"][:n], exit_status,
        speed_m_s=S["speed"][:n], accel_m_s2=S["accel"][:n], horizontal_distance_m=S["horizontal_distance"][:n],
    )
    series = rec.series(n)
    series["t"] = t_arr[:n]
    series["p_ref"], series["v_ref"] = p_ref_all[:n], v_ref_all[:n]
    if record:
        series["encoder_ticks"] = np.array(sensors.ticks, dtype=float).reshape(-1, 3)

    def _pct(a: list[float], q: float) -> float:
        return float(np.percentile(a, q)) if a else math.nan

    timing = {
        "controller_ms_p50": _pct(ctrl_ms, 50),
        "controller_ms_p99": _pct(ctrl_ms, 99),
        "controller_ms_max": float(max(ctrl_ms)) if ctrl_ms else math.nan,
        "plant_ms_mean": float(np.mean(plant_ms)) if plant_ms else math.nan,
        "plant_ms_p50": _pct(plant_ms, 50),
        "wall_s": time.perf_counter() - wall0,
        "setup_s": loop0 - wall0,
        "loop_s": time.perf_counter() - loop0,
    }
    if sensors.render_ms:
        timing["render_ms_p50"] = _pct(sensors.render_ms, 50)
        timing["render_ms_p99"] = _pct(sensors.render_ms, 99)
    return TrialResult(
        scenario=scenario.name,
        controller=getattr(ctrl, "name", type(ctrl).__name__),
        exit_status=exit_status,
        metrics=metrics,
        status_counts=dict(status_counts),
        timing=timing,
        series=series,
        error=error,
        counters={**pipeline.counters.as_dict(),
                  **({"sim_camera_frames_withheld": sensors.frames_withheld} if camera_fault is not None else {})},
    )
