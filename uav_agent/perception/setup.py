"""Everything a detector needs from one perception config: its parameters, the camera's
calibration and the bundle layout (``configs/perception.yaml`` names the two files). Shared by
the UAV agent, the simulator's closed loop and ``copa sim vehicle`` (whose renderer draws the
same bundle through the same calibration)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from common.bundle import BundleConfig, load_bundle
from common.camera import CameraCalibration, load_calibration
from common.config import ConfigError, resolve_config_path
from uav_agent.perception.config import DEFAULT_PERCEPTION, PerceptionConfig, load_perception_config


@dataclass(frozen=True)
class PerceptionSetup:
    """config; calibration and its file; bundle and its file."""

    config: PerceptionConfig
    calibration: CameraCalibration
    calibration_path: Path
    bundle: BundleConfig
    bundle_path: Path


def _resolve(name: str, beside: Path | None, what: str) -> Path:
    if beside is not None and (beside / name).exists():
        return beside / name
    return resolve_config_path(name, what=what)


def load_perception(cfg: PerceptionConfig | str | Path | None = None) -> PerceptionSetup:
    """From a config object or its YAML (default ``configs/perception.yaml``); the calibration and
    bundle files are taken beside the YAML, as given, or under ``configs/``. ConfigError (one line,
    naming the file) when any of them is missing or invalid."""
    beside = None
    if cfg is None or isinstance(cfg, (str, Path)):
        path = resolve_config_path(cfg or DEFAULT_PERCEPTION, what="perception config")
        beside = path.parent
        cfg = load_perception_config(path)
    calib_path = _resolve(cfg.calibration, beside, "camera calibration (perception.calibration)")
    bundle_path = _resolve(cfg.bundle, beside, "bundle layout (perception.bundle)")
    try:
        calibration = load_calibration(calib_path)
    except ValueError as err:
        raise ConfigError(str(err)) from None
    return PerceptionSetup(cfg, calibration, calib_path, load_bundle(bundle_path), bundle_path)
