"""Pinhole camera and visibility test (numpy). Camera frame C as OpenCV: x right, y down, z forward."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from common.config import CameraConfig


def project_point(p_in_C: np.ndarray, fx_px: float, fy_px: float) -> tuple[float, float]:
    """(u_I, v_I) in px from the principal point of a point p_in_C (3,) in m (z > 0 assumed)."""
    return fx_px * p_in_C[0] / p_in_C[2], fy_px * p_in_C[1] / p_in_C[2]


@dataclass(frozen=True)
class Camera:
    fx_px: float
    fy_px: float
    u_max_px: float
    v_max_px: float
    z_min_m: float

    @classmethod
    def from_config(cls, cfg: CameraConfig) -> "Camera":
        return cls(cfg.fx_px, cfg.fy_px, cfg.u_max_px, cfg.v_max_px, cfg.z_min_m)

    def project(self, p_in_C: np.ndarray) -> tuple[float, float]:
        return project_point(p_in_C, self.fx_px, self.fy_px)

    def is_visible(self, p_in_C: np.ndarray) -> bool:
        """In front (depth >= z_min) and inside the image."""
        if p_in_C[2] < self.z_min_m:
            return False
        u, v = self.project(p_in_C)
        return abs(u) <= self.u_max_px and abs(v) <= self.v_max_px
