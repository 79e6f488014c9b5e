"""Validated configuration: pydantic models loaded from YAML in ``configs/``.

Every model forbids unknown fields, so a typo fails at start-up naming the field. Angles are
given in degrees at this edge (``*_deg``) and converted to radians by properties.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any, TypeVar

import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

REPO_ROOT = Path(__file__).resolve().parent.parent
CONFIG_DIR = REPO_ROOT / "configs"

GRAVITY_M_S2 = 9.81


class ConfigError(ValueError):
    """A configuration file is missing, malformed or has an invalid field (named in the message)."""


class StrictModel(BaseModel):
    """Base for every config model: unknown fields are errors, values are validated on assignment,
    and no float may be infinite or NaN (``.inf`` in a YAML file is an error, never "disabled")."""

    model_config = ConfigDict(extra="forbid", validate_assignment=True, frozen=False, allow_inf_nan=False)


M = TypeVar("M", bound=BaseModel)


def _format_validation_error(err: ValidationError, source: str) -> str:
    lines = [f"invalid configuration in {source}:"]
    for e in err.errors():
        loc = ".".join(str(p) for p in e["loc"]) or "<root>"
        lines.append(f"  field '{loc}': {e['msg']} (got {e.get('input')!r})")
    return "\n".join(lines)


def parse_config(data: Any, model: type[M], source: str = "<dict>") -> M:
    """Validate ``data`` against ``model``; raise ConfigError naming each bad field."""
    try:
        return model.model_validate(data if data is not None else {})
    except ValidationError as err:
        raise ConfigError(_format_validation_error(err, source)) from None


def with_overrides(model: M, source: str = "override", **fields: Any) -> M:
    """A copy of ``model`` with ``fields`` replaced and the whole model validated again (pydantic's
    ``model_copy(update=...)`` skips validation, so a bad CLI override would slip through); raises
    ConfigError naming the field."""
    return parse_config({**model.model_dump(), **fields}, type(model), source)


def load_yaml(path: str | Path) -> Any:
    p = resolve_config_path(path)
    try:
        with open(p, encoding="utf-8") as fh:
            return yaml.safe_load(fh)
    except yaml.YAMLError as err:
        raise ConfigError(f"malformed YAML in {p}: {err}") from None


def load_config(path: str | Path, model: type[M]) -> M:
    """Load a YAML file and validate it against ``model``."""
    p = resolve_config_path(path)
    return parse_config(load_yaml(p), model, str(p))


def resolve_config_path(path: str | Path, base: Path = CONFIG_DIR, what: str = "configuration file") -> Path:
    """A path as given, or relative to ``base`` (default ``configs/``) when it does not exist as given."""
    p = Path(path)
    if p.exists():
        return p
    alt = base / p
    if alt.exists():
        return alt
    raise ConfigError(f"{what} not found: {path}")


# --------------------------------------------------------------------------------------------
# Physical models shared by the MPC, the simulator and the agents.
# --------------------------------------------------------------------------------------------


class CameraConfig(StrictModel):
    """Pinhole camera; (u_I, v_I) are measured from the principal point, in pixels."""

    width_px: int = Field(640, gt=0)
    height_px: int = Field(480, gt=0)
    hfov_deg: float = Field(106.0, gt=0.0, lt=180.0)
    vfov_deg: float = Field(93.0, gt=0.0, lt=180.0)
    z_min_m: float = Field(0.3, gt=0.0, description="minimum target depth along the optical axis")

    @property
    def fx_px(self) -> float:
        return (self.width_px / 2.0) / math.tan(math.radians(self.hfov_deg) / 2.0)

    @property
    def fy_px(self) -> float:
        return (self.height_px / 2.0) / math.tan(math.radians(self.vfov_deg) / 2.0)

    @property
    def u_max_px(self) -> float:
        return self.width_px / 2.0

    @property
    def v_max_px(self) -> float:
        return self.height_px / 2.0


class GimbalConfig(StrictModel):
    """Single-axis pitch gimbal. theta = 0: optical axis along -z_B (straight down)."""

    angle_min_deg: float = -83.0
    angle_max_deg: float = 83.0
    rate_max_deg_s: float = Field(180.0, gt=0.0)
    p_C_in_B_m: tuple[float, float, float] = Field(
        (0.08, 0.0, -0.06), description="camera optical centre (on the gimbal axis) in B, metres"
    )

    @model_validator(mode="after")
    def _check_range(self) -> "GimbalConfig":
        if not self.angle_min_deg < self.angle_max_deg:
            raise ValueError("angle_min_deg must be below angle_max_deg")
        return self

    @property
    def angle_min_rad(self) -> float:
        return math.radians(self.angle_min_deg)

    @property
    def angle_max_rad(self) -> float:
        return math.radians(self.angle_max_deg)

    @property
    def rate_max_rad_s(self) -> float:
        return math.radians(self.rate_max_deg_s)

    # the unit-less names, still read by uav_agent/ and sim/gimbal.py, sim/vehicle/
    @property
    def angle_min(self) -> float:
        return math.radians(self.angle_min_deg)

    @property
    def angle_max(self) -> float:
        return math.radians(self.angle_max_deg)

    @property
    def rate_max(self) -> float:
        return math.radians(self.rate_max_deg_s)


class QuadrotorConfig(StrictModel):
    """The paper's 2 kg quadrotor and the flight envelope of its simulation."""

    mass_kg: float = Field(2.0, gt=0.0)
    thrust_to_weight: float = Field(2.5, gt=1.0)
    body_rate_max_rad_s: float = Field(1.0, gt=0.0)
    speed_max_m_s: float = Field(12.0, gt=0.0)
    accel_max_m_s2: float = Field(3.0, gt=0.0)

    @property
    def thrust_max_m_s2(self) -> float:
        """Largest mass-normalized collective thrust, m/s^2."""
        return self.thrust_to_weight * GRAVITY_M_S2


class UGVConfig(StrictModel):
    """Differential-drive UGV: geometry (used by the plant and by the odometry) and envelope."""

    wheel_radius_m: float = Field(0.1, gt=0.0)
    track_width_m: float = Field(0.5, gt=0.0)
    encoder_ticks_per_rev: int = Field(2048, gt=0)
    speed_max_m_s: float = Field(10.0, gt=0.0)
    accel_max_m_s2: float = Field(3.0, gt=0.0)
    yaw_rate_max_rad_s: float = Field(1.0, gt=0.0)
    speed_time_constant_s: float = Field(0.3, gt=0.0, description="first-order speed response")
    yaw_rate_time_constant_s: float = Field(0.2, gt=0.0, description="first-order yaw-rate response")


class VehicleConfig(StrictModel):
    """The robots: UAV airframe and envelope, camera, gimbal, UGV. ``configs/vehicle.yaml``."""

    quadrotor: QuadrotorConfig = QuadrotorConfig()
    camera: CameraConfig = CameraConfig()
    gimbal: GimbalConfig = GimbalConfig()
    ugv: UGVConfig = UGVConfig()


def load_vehicle(path: str | Path = "vehicle.yaml") -> VehicleConfig:
    return load_config(path, VehicleConfig)
