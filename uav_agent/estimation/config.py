"""Configuration of the relative-state estimator (``configs/estimator.yaml``).

Units are in the field names; angles in degrees at this edge (``*_deg``), converted by
properties. Noise densities are the 1-sigma of white noise per square root of a hertz
(``*_per_rt_hz``): their squares are power spectral densities. Why each default: the YAML file.
Every number is finite and bounded (NaN and inf are rejected).
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Literal

from pydantic import Field, model_validator

from common.config import StrictModel, load_config


def _f(default: float, *, gt: float | None = None, ge: float | None = None, le: float, description: str):
    """A finite float field with bounds."""
    return Field(default, gt=gt, ge=ge, le=le, allow_inf_nan=False, description=description)


class ProcessNoiseConfig(StrictModel):
    """White noise on the model's inputs (u = [T, Omega_B, theta_dot], Psi = [a_N, Omega_N]), which
    is what the model leaves out: motor and rate-loop lag, drag, the UGV-motion messages' noise and
    the omitted angular acceleration of N."""

    thrust_m_s2_per_rt_hz: float = _f(0.1, gt=0.0, le=100.0, description="on T (along z_B)")
    body_rate_rad_s_per_rt_hz: float = _f(0.01, gt=0.0, le=10.0, description="on each Omega_B axis")
    gimbal_rate_rad_s_per_rt_hz: float = _f(0.1, gt=0.0, le=10.0, description="on theta_dot")
    ugv_accel_m_s2_per_rt_hz: float = _f(0.075, gt=0.0, le=100.0, description="on each axis of a_N")
    ugv_yaw_rate_rad_s_per_rt_hz: float = _f(0.02, gt=0.0, le=10.0, description="on each axis of Omega_N")
    accel_bias_m_s3_per_rt_hz: float = _f(0.1, gt=0.0, le=100.0, description="random walk of the bias")


class TagConfig(StrictModel):
    """The bundle pose (``BundlePose``: R_C_N, p_N_in_C with its 6x6 covariance in C)."""

    gate_chi2: float = _f(27.86, gt=0.0, le=1e6, description="Mahalanobis gate, 6 dof")
    cov_scale: float = _f(1.0, gt=0.0, le=1e6, description="multiplies the pose's covariance")
    min_position_sigma_m: float = _f(0.005, ge=0.0, le=10.0, description="floor added per axis")
    min_attitude_sigma_deg: float = _f(0.2, ge=0.0, le=90.0, description="floor added per axis")
    uv_fallback: bool = Field(True, description="bearing-only update when the pose is gated")
    uv_sigma_px: float = _f(2.0, gt=0.0, le=1e4, description="of the bundle centre's (u_I, v_I)")
    uv_gate_chi2: float = _f(18.42, gt=0.0, le=1e6, description="Mahalanobis gate, 2 dof")

    @property
    def min_attitude_sigma_rad(self) -> float:
        return math.radians(self.min_attitude_sigma_deg)


class AttitudeConfig(StrictModel):
    """The autopilot's attitude (roll and pitch relative to N while the UGV is level) and rates."""

    tilt_sigma_deg: float = _f(0.5, gt=0.0, le=90.0, description="per axis of the body 'up' vector")
    gate_chi2: float = _f(21.11, gt=0.0, le=1e6, description="Mahalanobis gate, 3-vector")
    use_measured_rates: bool = Field(True, description="predict with the measured body rates")
    rates_max_age_s: float = _f(0.03, gt=0.0, le=1.0, description="older measured rates: the command")
    max_rate_rad_s: float = _f(20.0, gt=0.0, le=1000.0, description="larger rates are invalid")

    @property
    def tilt_sigma_rad(self) -> float:
        return math.radians(self.tilt_sigma_deg)


class GimbalFeedbackConfig(StrictModel):
    """The gimbal's angle feedback."""

    sigma_deg: float = _f(0.3, gt=0.0, le=90.0, description="angle reading")
    gate_chi2: float = _f(15.14, gt=0.0, le=1e6, description="Mahalanobis gate, 1 dof")

    @property
    def sigma_rad(self) -> float:
        return math.radians(self.sigma_deg)


class InitConfig(StrictModel):
    """Prior before the first accepted tag pose; the pose's own covariance then takes over."""

    position_sigma_m: float = _f(1.0, gt=0.0, le=100.0, description="per axis")
    velocity_sigma_m_s: float = _f(2.0, gt=0.0, le=100.0, description="per axis: velocity unknown")
    attitude_sigma_deg: float = _f(20.0, gt=0.0, le=180.0, description="per axis")
    gimbal_sigma_deg: float = _f(2.0, gt=0.0, le=180.0, description="gimbal angle")
    accel_bias_sigma_m_s2: float = _f(0.3, gt=0.0, le=100.0, description="per axis")
    gimbal_max_age_s: float = _f(0.1, gt=0.0, le=10.0, description="gimbal reading usable to initialise")

    @property
    def attitude_sigma_rad(self) -> float:
        return math.radians(self.attitude_sigma_deg)

    @property
    def gimbal_sigma_rad(self) -> float:
        return math.radians(self.gimbal_sigma_deg)


class DivergenceConfig(StrictModel):
    """When the filter resets itself (and re-initialises from the next tag pose)."""

    max_position_sigma_m: float = _f(2.0, gt=0.0, le=1e3, description="largest per-axis sigma")
    max_attitude_sigma_deg: float = _f(45.0, gt=0.0, le=180.0, description="largest per-axis sigma")
    max_consecutive_gated: int = Field(15, ge=1, le=100000, description="tag poses gated in a row")
    max_consecutive_pose_gated: int = Field(
        45, ge=1, le=100000, description="tag poses gated in a row, their bearing fused or not")
    max_consecutive_gimbal_gated: int = Field(
        25, ge=1, le=100000, description="gimbal angle readings gated in a row")
    max_predict_gap_s: float = _f(1.0, gt=0.0, le=60.0, description="longer gap between predicts")

    @property
    def max_attitude_sigma_rad(self) -> float:
        return math.radians(self.max_attitude_sigma_deg)


class EstimatorConfig(StrictModel):
    """The relative-state estimator (``uav_agent.estimation.RelativeStateEstimator``)."""

    accel_bias: bool = Field(True, description="estimate an acceleration bias in N (3 states)")
    frame_angular_acceleration: bool = Field(
        True, description="apply the -beta x p term f_Psi omits, as a velocity jump where Omega_N steps")
    delayed_update: Literal["linear", "refilter"] = Field(
        "linear", description="how a delayed measurement reaches the later nodes (see filter.py)")
    history_s: float = _f(0.3, gt=0.0, le=5.0, description="oldest usable measurement stamp (behind now)")
    max_future_s: float = _f(0.1, ge=0.0, le=5.0, description="newest usable stamp (ahead of now)")
    node_merge_s: float = _f(0.001, ge=0.0, le=0.1, description="stamps this close share a history node")
    max_step_s: float = _f(0.02, gt=0.0, le=1.0, description="longest RK4 step of a predict")
    max_nodes: int = Field(400, ge=8, le=100000, description="bound on the history length")
    dead_reckoning_after_s: float = _f(0.15, gt=0.0, le=60.0, description="unseen this long: dead-reckoning")
    visible_timeout_s: float = _f(0.15, gt=0.0, le=60.0, description="target_visible needs a pose this recent")
    process_noise: ProcessNoiseConfig = ProcessNoiseConfig()
    tag: TagConfig = TagConfig()
    attitude: AttitudeConfig = AttitudeConfig()
    gimbal: GimbalFeedbackConfig = GimbalFeedbackConfig()
    init: InitConfig = InitConfig()
    divergence: DivergenceConfig = DivergenceConfig()

    @model_validator(mode="after")
    def _check(self) -> "EstimatorConfig":
        if self.node_merge_s * 4 > self.max_step_s:
            raise ValueError("node_merge_s must be below a quarter of max_step_s")
        return self


def load_estimator_config(path: str | Path = "estimator.yaml") -> EstimatorConfig:
    """Load and validate ``configs/estimator.yaml`` (or ``path``); ConfigError names a bad field."""
    return load_config(path, EstimatorConfig)
