"""The lens inversion, the config section, bad inputs, the benchmark."""

import cv2
import numpy as np
import pytest

from common.config import ConfigError, parse_config
from sim.config import RenderConfig, SimConfig, load_sim_config
from sim.render.bench import bench_render
from sim.render.lens import check_calibration, pixel_rays
from sim.render.renderer import CameraRenderer
from sim.render.textures import PlanarTexture


@pytest.mark.parametrize(
    "dist",
    [None, [-0.08, 0.012, 4e-4, -3e-4, -0.001], [-0.2, 0.03, 1e-3, 0, 0.0, 0.1, 0.01, 0.0], [0.05, -0.01, 0.0, 0.0]],
)
def test_pixel_rays_invert_the_calibrated_projection(dist):
    K = np.array([[241.0, 0.0, 318.0], [0.0, 229.0, 242.0], [0.0, 0.0, 1.0]])
    K_, d, size = check_calibration(K, dist, (640, 480))
    rays, ok = pixel_rays(K_, d, size)
    assert ok.all()
    P = np.concatenate([rays.reshape(-1, 2).astype(float), np.ones((640 * 480, 1))], 1)
    uv, _ = cv2.projectPoints(P, np.zeros(3), np.zeros(3), K, None if dist is None else np.array(dist, float))
    u, v = np.meshgrid(np.arange(640.0), np.arange(480.0))
    err = np.linalg.norm(uv.reshape(-1, 2) - np.stack([u.ravel(), v.ravel()], 1), axis=1)
    assert err.max() < 1e-3


@pytest.mark.parametrize(
    "K, dist, size",
    [(np.eye(2), None, (640, 480)), (np.diag([-1.0, 1.0, 1.0]), None, (640, 480)),
     (np.eye(3), [0.1] * 6, (640, 480)), (np.eye(3), [np.nan] * 5, (640, 480)), (np.eye(3), None, (4, 480))],
)
def test_bad_calibrations_are_refused(K, dist, size):
    with pytest.raises(ValueError):
        check_calibration(K, dist, size)


def test_bad_textures_are_refused():
    for img, s in ((np.zeros((10, 10), np.float32), 0.01), (np.zeros((10, 10, 3), np.uint8), 0.01),
                   (np.zeros((10, 10), np.uint8), 0.0), (np.zeros((10, 10), np.uint8), float("nan"))):
        with pytest.raises(ValueError):
            PlanarTexture(img, s)


def test_render_section_loads_and_names_bad_fields():
    assert load_sim_config().render == RenderConfig()
    assert SimConfig.model_validate({}).render == RenderConfig()  # older configs without render: still load
    for bad, field in (({"noise": {"read_sigma_dn": -1}}, "render.noise.read_sigma_dn"),
                       ({"rate_hz": float("inf")}, "render.rate_hz"),
                       ({"ground": {"tile_px": 1000}}, "render.ground"),
                       ({"map_step_px": 3}, "render.map_step_px"),
                       ({"encoding": "rgb16"}, "render.encoding"),
                       ({"clutter": {"size_m": [0.5, 0.1]}}, "render.clutter"),
                       ({"sky": {"haze_visibility_m": float("nan")}}, "render.sky.haze_visibility_m")):
        with pytest.raises(ConfigError, match=field.replace(".", r"\.")):
            parse_config({"render": bad}, SimConfig)


def test_noiseless_sim_config_renders_an_ideal_camera():
    r = SimConfig().noiseless().render
    assert r.noise.read_sigma_dn == 0.0 and r.noise.shot_dn == 0.0 and not r.blur.enabled
    assert r.latency_s == 0.0 and r.exposure.drift_sigma == 0.0 and r.exposure.step_rate_hz == 0.0
    assert r.ground == RenderConfig().ground  # the scene stays


def test_bgr8_output(calib):
    K, dist, size = calib
    cfg = RenderConfig().ideal().model_copy(update={"encoding": "bgr8"})
    from sim.render.bench import pose_sequence

    img = CameraRenderer(K, dist, size, cfg, np.random.default_rng(0)).render(pose_sequence(1)[0])
    assert img.shape == (480, 640, 3) and img.dtype == np.uint8
    assert np.array_equal(img[..., 0], img[..., 2])


def test_bench_render_reports_percentiles():
    out = bench_render(4, pin=False)
    assert out["n"] == 4 and 0 < out["p50"] <= out["p99"] < 1000
