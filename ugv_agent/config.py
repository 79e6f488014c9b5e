"""UGV agent configuration (``configs/ugv.yaml``), validated; errors name the field."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Union

from pydantic import Field, PrivateAttr, field_validator

from common.config import ConfigError, StrictModel, UGVConfig, load_config, load_vehicle
from common.realtime import GcConfig
from common.telemetry import TelemetryConfig
from common.topics import check_id
from common.transport import TransportConfig
from ugv_agent.encoders import SerialEncoderConfig, SimEncoderConfig
from ugv_agent.odometry import OdometryConfig
from ugv_agent.plausibility import PlausibilityConfig

EncoderSpec = Annotated[Union[SimEncoderConfig, SerialEncoderConfig], Field(discriminator="kind")]


class UGVAgentConfig(StrictModel):
    """The UGV agent.

    robot_id: this UGV's id (key chunk of copa/<fleet>/ugv/<id>/...); vehicle_config: the YAML
    with the shared ``VehicleConfig`` (its ``ugv`` part gives wheel radius, track width and
    ticks per revolution), relative to this file's folder, then ``configs/``; publish_rate_hz:
    motion estimates per second; status_period_s: AgentStatus period (s); stale_after_s: the
    estimate is flagged invalid when the newest reading is older than this (s);
    min_encoder_rate_fraction: ... or when the encoder readings arrive slower than this fraction
    of ``odometry.sample_rate_hz`` (over the input's rate window); plausibility: the encoder
    checks against the vehicle's envelope (``ugv_agent.plausibility``); telemetry: Rerun output
    (``common.telemetry``; off by default); gc: garbage collection between cycles (``common.realtime``).
    """

    robot_id: str = "ugv1"
    vehicle_config: str = "vehicle.yaml"
    publish_rate_hz: float = Field(50.0, gt=0.0, le=1000.0)
    status_period_s: float = Field(1.0, gt=0.0, le=3600.0)
    stale_after_s: float = Field(0.1, gt=0.0, le=10.0)
    min_encoder_rate_fraction: float = Field(0.5, gt=0.0, le=1.0)
    encoder: EncoderSpec = SimEncoderConfig()
    odometry: OdometryConfig = OdometryConfig()
    plausibility: PlausibilityConfig = PlausibilityConfig()
    transport: TransportConfig = TransportConfig()
    telemetry: TelemetryConfig = TelemetryConfig()
    gc: GcConfig = GcConfig()

    _source_dir: Path | None = PrivateAttr(None)

    @field_validator("robot_id")
    @classmethod
    def _check_robot_id(cls, v: str) -> str:
        return check_id(v, "robot_id")

    def ugv(self) -> UGVConfig:
        """The UGV geometry from ``vehicle_config``."""
        candidates = []
        if self._source_dir is not None:
            candidates.append(self._source_dir / self.vehicle_config)
        candidates.append(Path(self.vehicle_config))
        for c in candidates:
            if c.exists():
                return load_vehicle(c).ugv
        return load_vehicle(self.vehicle_config).ugv  # resolve_config_path: configs/ fallback


def load_agent_config(path: str | Path) -> UGVAgentConfig:
    cfg = load_config(path, UGVAgentConfig)
    from common.config import resolve_config_path

    cfg._source_dir = resolve_config_path(path).resolve().parent
    return cfg


__all__ = ["UGVAgentConfig", "load_agent_config", "ConfigError"]
