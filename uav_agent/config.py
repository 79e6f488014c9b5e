"""The UAV agent's configuration (``configs/uav.yaml``; the loopback demo's ``configs/uav.yaml``).

Every section is validated at start-up (unknown fields, out-of-range and non-finite numbers,
missing files: one line naming the field). Paths are relative to the config file's folder, then
``configs/``. Units are in the field names.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Literal, Union

from pydantic import Field, PrivateAttr, field_validator, model_validator

from common.config import (
    ConfigError, StrictModel, VehicleConfig, load_config, load_vehicle, resolve_config_path,
)
from common.realtime import GcConfig
from common.reference import ReferenceSpec
from common.telemetry import TelemetryConfig
from common.topics import check_id
from common.transport import TransportConfig
from uav_agent.mavlink.config import MavlinkLinkConfig
from uav_agent.prediction.factory import PredictorChoice


class ZenohCameraConfig(StrictModel):
    """Frames arrive over Zenoh as bulk ``CameraFrameHeader`` messages on
    ``copa/<fleet>/uav/<robot>/camera`` (the simulator's camera; robot: None = this UAV)."""

    kind: Literal["zenoh"] = "zenoh"
    robot: str | None = Field(None, description="whose camera topic (default: this UAV's robot_id)")
    queue_size: int = Field(2, gt=0, le=1000, description="frames kept; the perception thread takes the newest")


def _camera_spec():
    from uav_agent.perception.camera import FolderCameraConfig, VideoCaptureConfig

    return Annotated[Union[ZenohCameraConfig, VideoCaptureConfig, FolderCameraConfig], Field(discriminator="kind")]


CameraSpec = _camera_spec()


class ControlConfig(StrictModel):
    """The control loop: rate (Hz), the method and its MPC config file (None:
    ``configs/mpc/<method>.yaml``), the reference relative trajectory of B in N."""

    rate_hz: float = Field(100.0, gt=0.0, le=1000.0, description="control cycles per second")
    method: Literal["copa", "coni", "coni-poi", "coni-pid"] = "copa"
    mpc_config: str | None = Field(None, description="MPC YAML (default: configs/mpc/<method>.yaml)")
    reference: ReferenceSpec = Field(default_factory=lambda: {"kind": "circle", "radius_m": 1.0,
                                                              "rate_rad_s": 0.5, "height_m": 2.0})
    ugv_history_s: float = Field(1.0, gt=0.0, le=60.0, description="UGV-motion history the predictor gets (s)")
    step_budget_ms: float | None = Field(
        6.0, gt=0.0, le=1000.0, description="wall-clock budget of one MPC step (ms; OSQP's time limit is what is "
        "left after the linearization): a step never overruns the control period; None: iterations only")
    cold_step_budget_ms: float | None = Field(
        30.0, gt=0.0, le=1000.0, description="wall-clock budget of a cold-start MPC step (ms: the first state "
        "and after a hover fallback; it may make one cycle late); None: step_budget_ms")


class FlightConfig(StrictModel):
    """The flight sequence (``uav_agent.flight``): wait for the autopilot's heartbeat and a first
    tag detection; arm; take off to the reference height; stream setpoints >= prestream_s, then
    request OFFBOARD; follow; land on ``copa uav land``, SIGTERM or a failsafe. ``arm: false``
    (``--no-arm``) flies only once a person has armed and switched the vehicle to OFFBOARD."""

    arm: bool = Field(True, description="arm, take off and switch to OFFBOARD ourselves")
    heartbeat_timeout_s: float = Field(30.0, gt=0.0, le=3600.0, description="wait for the autopilot (s)")
    tag_timeout_s: float = Field(120.0, gt=0.0, le=36000.0, description="wait for a first tag detection (s)")
    require_tag_before_arm: bool = Field(True, description="arm only after the bundle has been seen")
    takeoff_height_m: float | None = Field(None, gt=0.0, le=100.0,
                                           description="takeoff height above ground (default: the reference's)")
    takeoff_timeout_s: float = Field(20.0, gt=0.0, le=600.0, description="reach the takeoff height within (s)")
    takeoff_tolerance_m: float = Field(0.3, gt=0.0, le=10.0, description="height counts as reached within (m)")
    prestream_s: float = Field(1.5, ge=1.0, le=60.0, description="setpoints streamed before OFFBOARD (s, PX4: >= 1)")
    offboard_attempts: int = Field(3, ge=1, le=20, description="OFFBOARD requests before giving up")
    land_on_exit: bool = Field(True, description="SIGTERM/SIGINT: land before exiting (when flying)")
    land_timeout_s: float = Field(30.0, gt=0.0, le=600.0, description="wait for touchdown/disarm after a land (s)")
    max_hover_thrust: float = Field(0.8, gt=0.0, le=1.0, description="refuse to fly with MPC_THR_HOVER above this")


class FailsafeConfig(StrictModel):
    """nominal -> degraded -> failsafe (``uav_agent.supervisor``). UGV data older than
    ugv_stale_s: degraded (the predictor holds its last forecast); target unseen longer than
    target_lost_s: degraded (hold the relative position, the gimbal points at the predicted
    target); longer than target_lost_failsafe_s, MPC hover fallback for longer than
    mpc_failure_failsafe_s, or no relative state for longer than no_state_failsafe_s while
    following: failsafe (land). The flight-controller link counts as lost after the link's
    ``link_timeout_s``: failsafe (the autopilot's own offboard-loss failsafe acts)."""

    ugv_stale_s: float = Field(0.2, gt=0.0, le=60.0)
    target_lost_s: float = Field(1.0, gt=0.0, le=60.0)
    target_lost_failsafe_s: float = Field(8.0, gt=0.0, le=600.0)
    mpc_failure_failsafe_s: float = Field(1.0, gt=0.0, le=60.0)
    mpc_fallback_steps: int = Field(
        3, ge=1, le=10000,
        description="MPC steps in a row on a fallback before the state is degraded (steps; a lone step "
                    "that ran out of its time budget flies its shifted plan and is only counted)")
    no_state_failsafe_s: float = Field(2.0, gt=0.0, le=60.0)
    min_offboard_loss_timeout_s: float = Field(0.1, gt=0.0, le=10.0, description="COM_OF_LOSS_T accepted from")
    max_offboard_loss_timeout_s: float = Field(2.0, gt=0.0, le=60.0, description="... up to (s)")
    # input monitors (uav_agent.supervisor): each one a degraded reason while it holds
    camera_stale_s: float = Field(0.15, gt=0.0, le=60.0, description="no camera frame this long: camera silent (s)")
    frame_max_age_s: float = Field(0.3, gt=0.0, le=60.0,
                                   description="frames older than this on arrival are stale: not detected (s)")
    autopilot_stale_s: float = Field(0.2, gt=0.0, le=60.0,
                                     description="no attitude from the autopilot this long: autopilot silent (s)")
    attitude_delay_s: float = Field(0.12, gt=0.0, le=10.0,
                                    description="attitude this much later than the quickest recent one: delayed (s)")
    attitude_clock_window_s: float = Field(5.0, gt=0.0, le=3600.0,
                                           description="window of the quickest attitude latency (s)")
    gimbal_window_s: float = Field(0.1, gt=0.0, le=10.0, description="gimbal-tracking check window (s)")
    gimbal_lag_s: float = Field(0.04, ge=0.0, le=10.0, description="servo lag plus feedback latency (s)")
    gimbal_min_motion_rad: float = Field(0.01, gt=0.0, le=1.0,
                                         description="commanded motion in the window below which nothing is judged")
    gimbal_follow_ratio: float = Field(0.3, gt=0.0, lt=1.0,
                                       description="measured / commanded motion below this: gimbal stuck")
    gimbal_probe_rate_rad_s: float = Field(
        0.2, ge=0.0, le=5.0,
        description="probing square wave of rate added to a gimbal asked to hold still, so a jam shows (rad/s; 0: off)")
    gimbal_probe_half_period_s: float = Field(0.1, gt=0.0, le=10.0, description="each half of the probe (s)")
    gimbal_probe_after_s: float = Field(0.05, ge=0.0, le=60.0,
                                        description="the controller asks too little motion this long: probe (s)")
    loop_stall_s: float = Field(0.1, gt=0.0, le=60.0, description="no control cycle this long: loop stalled (s)")
    reason_hold_s: float = Field(0.3, ge=0.0, le=60.0,
                                 description="a degraded reason stays this long after it last held (no flapping)")

    @model_validator(mode="after")
    def _order(self) -> "FailsafeConfig":
        if self.target_lost_failsafe_s <= self.target_lost_s:
            raise ValueError("target_lost_failsafe_s must exceed target_lost_s")
        if self.max_offboard_loss_timeout_s < self.min_offboard_loss_timeout_s:
            raise ValueError("max_offboard_loss_timeout_s must be >= min_offboard_loss_timeout_s")
        if self.gimbal_probe_rate_rad_s > 0.0 and (
                self.gimbal_probe_half_period_s < self.gimbal_window_s
                or self.gimbal_probe_rate_rad_s * self.gimbal_window_s < 1.5 * self.gimbal_min_motion_rad):
            raise ValueError("gimbal probe too small to be judged: it needs gimbal_probe_half_period_s >= "
                             "gimbal_window_s and gimbal_probe_rate_rad_s * gimbal_window_s >= "
                             "1.5 * gimbal_min_motion_rad")
        return self


class PublishConfig(StrictModel):
    """What the agent publishes over Zenoh and how often (Hz; status: period s)."""

    estimate_hz: float = Field(50.0, gt=0.0, le=1000.0)
    plan_hz: float = Field(10.0, gt=0.0, le=1000.0)
    forecast_hz: float = Field(10.0, gt=0.0, le=1000.0)
    status_period_s: float = Field(1.0, gt=0.0, le=3600.0)


class UAVAgentConfig(StrictModel):
    """``configs/uav.yaml``: this UAV (robot_id) following one UGV (ugv_id)."""

    robot_id: str = "uav1"
    ugv_id: str = "ugv1"
    vehicle_config: str = "vehicle.yaml"
    perception_config: str = Field("perception.yaml", description="detector, calibration and bundle files")
    estimator_config: str = Field("estimator.yaml", description="relative-state estimator")
    camera: CameraSpec = ZenohCameraConfig()
    control: ControlConfig = ControlConfig()
    predictor: PredictorChoice = PredictorChoice()
    link: MavlinkLinkConfig = MavlinkLinkConfig()
    flight: FlightConfig = FlightConfig()
    failsafe: FailsafeConfig = FailsafeConfig()
    publish: PublishConfig = PublishConfig()
    transport: TransportConfig = TransportConfig()
    telemetry: TelemetryConfig = TelemetryConfig()
    gc: GcConfig = GcConfig()

    _source_dir: Path | None = PrivateAttr(None)

    @field_validator("robot_id", "ugv_id")
    @classmethod
    def _check_ids(cls, v: str) -> str:
        return check_id(v, "robot id")

    def path(self, name: str, what: str) -> Path:
        """A file named in this config: beside the config file, as given, or under configs/."""
        if self._source_dir is not None and (self._source_dir / name).exists():
            return self._source_dir / name
        return resolve_config_path(name, what=what)

    def vehicle(self) -> VehicleConfig:
        return load_vehicle(self.path(self.vehicle_config, "vehicle config (vehicle_config)"))


def load_agent_config(path: str | Path = "uav.yaml") -> UAVAgentConfig:
    """Load and validate the agent's YAML; every file it names must exist (ConfigError naming it)."""
    p = resolve_config_path(path, what="UAV agent config")
    cfg = load_config(p, UAVAgentConfig)
    cfg._source_dir = p.parent
    for name, what in ((cfg.vehicle_config, "vehicle_config"), (cfg.perception_config, "perception_config"),
                       (cfg.estimator_config, "estimator_config")):
        try:
            cfg.path(name, what)
        except ConfigError as err:
            raise ConfigError(f"{p}: {what}: {err}") from None
    if cfg.control.mpc_config is not None:
        try:
            cfg.path(cfg.control.mpc_config, "control.mpc_config")
        except ConfigError as err:
            raise ConfigError(f"{p}: control.mpc_config: {err}") from None
    return cfg
