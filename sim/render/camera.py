"""The simulated UAV camera as the simulator hosts it (closed loop and ``copa sim vehicle``): the
renderer set up from the agent's own perception files (the calibration the detector undistorts
with, the bundle it looks for), so the simulated camera is the calibrated one."""

from __future__ import annotations

import numpy as np

from common.bundle import BundleConfig, exact_px_per_m, render_bundle_top_view
from sim.config import SimConfig
from sim.render.renderer import CameraRenderer
from sim.render.textures import PlanarTexture

MIN_BUNDLE_PX_PER_M = 1000.0  # bundle print resolution of at least 1 mm per texel


def bundle_texture(bundle: BundleConfig) -> PlanarTexture:
    """The bundle's print in N's plane, at a resolution whose pixel edges hold every cell edge."""
    px_per_m = exact_px_per_m(bundle, MIN_BUNDLE_PX_PER_M)
    return PlanarTexture(render_bundle_top_view(bundle, px_per_m), 1.0 / px_per_m)


def make_renderer(perception, sim_cfg: SimConfig, rng: np.random.Generator) -> CameraRenderer:
    """A renderer for ``perception`` (a ``uav_agent.perception.setup.PerceptionSetup``)."""
    calib = perception.calibration
    return CameraRenderer(calib.K, calib.dist, calib.size, sim_cfg.render, rng, bundle=bundle_texture(perception.bundle))
