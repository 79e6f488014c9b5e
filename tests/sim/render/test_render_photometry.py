"""Motion blur, sensor noise, exposure, determinism."""

import math

import numpy as np
import pytest

from sim.config import RenderConfig
from sim.render.bench import look_at, pose_sequence
from sim.render.radiometry import ExposureProcess
from sim.render.renderer import CameraRenderer
from sim.render.textures import synthetic_bundle
from sim.render.world import RenderWorld

FAR = np.array([60.0, 60.0, 0.0])  # a UGV out of view


def _nadir(height=2.0, **kw):
    c = np.array([0.0, 0.0, height])
    R = np.array([[0.0, -1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])  # x_C = -y_W, y_C = -x_W, z_C down
    return RenderWorld(t_s=kw.pop("t_s", 0.0), R_W_C=R, p_C_in_W=c, p_N_in_W=kw.pop("p_N", FAR), yaw_N_rad=0.0, **kw)


def _grad_energy(img, direction):
    """Mean squared derivative along a unit direction (px)."""
    f = img.astype(float)
    gx = np.zeros_like(f)
    gy = np.zeros_like(f)
    gx[:, 1:-1] = (f[:, 2:] - f[:, :-2]) / 2
    gy[1:-1, :] = (f[2:, :] - f[:-2, :]) / 2
    g = gx * direction[0] + gy * direction[1]
    return float((g[20:-20, 20:-20] ** 2).mean())


@pytest.mark.parametrize("ground_downsample, drop", [(1, 1.3), (2, 1.15)])
def test_motion_blur_grows_with_image_speed_and_is_absent_at_rest(calib, ground_downsample, drop):
    K, _, size = calib
    base = RenderConfig().ideal().model_copy(update={"ground_downsample": ground_downsample})
    cfg = base.model_copy(update={"blur": base.blur.model_copy(update={"enabled": True})})
    no_blur = CameraRenderer(K, None, size, base, np.random.default_rng(0))
    r = CameraRenderer(K, None, size, cfg, np.random.default_rng(0))
    still = r.render(_nadir())
    assert r.last_info.ground_streak_px == (0.0, 0.0)
    assert np.array_equal(still, no_blur.render(_nadir()))
    T = 0.01
    along, across, lengths = [], [], []
    for v in (0.0, 2.0, 5.0):  # camera along +x_W: the ground moves along +y_C in the image (y_C = -x_W)
        img = r.render(_nadir(v_C_in_W=np.array([v, 0.0, 0.0]), exposure_s=T))
        dx, dy = r.last_info.ground_streak_px
        lengths.append(math.hypot(dx, dy))
        along.append(_grad_energy(img, (0.0, 1.0)))
        across.append(_grad_energy(img, (1.0, 0.0)))
    # length = image speed x exposure: fy v / Z T at the nadir (no distortion)
    assert lengths[0] == 0.0
    for v, L in zip((2.0, 5.0), lengths[1:]):
        assert abs(L - K[1, 1] * v / 2.0 * T) < 0.02 * L
    # detail goes, and more along the motion than across it
    assert along[0] > drop * along[1] and along[1] > drop * along[2], along
    aniso = np.array(along) / np.array(across)
    assert aniso[0] > aniso[1] > aniso[2] and aniso[2] < 0.75 * aniso[0], aniso


def test_a_ugv_moving_with_the_camera_stays_sharp_while_the_ground_blurs(calib):
    K, _, size = calib
    base = RenderConfig().ideal()
    cfg = base.model_copy(update={"blur": base.blur.model_copy(update={"enabled": True})})
    bundle, _ = synthetic_bundle()
    r = CameraRenderer(K, None, size, cfg, np.random.default_rng(0), bundle=bundle)
    v = np.array([4.0, 1.0, 0.0])
    rest = r.render(_nadir(p_N=np.zeros(3)))
    moving = r.render(_nadir(p_N=np.zeros(3), v_C_in_W=v, v_N_in_W=v, exposure_s=0.01))
    assert math.hypot(*r.last_info.ground_streak_px) > 4.0
    assert math.hypot(*r.last_info.ugv_streak_px) < 1e-6
    x0, y0, x1, y1 = r.last_info.ugv_rect
    cx, cy = (x0 + x1) // 2, (y0 + y1) // 2
    assert np.array_equal(moving[cy - 25 : cy + 25, cx - 25 : cx + 25], rest[cy - 25 : cy + 25, cx - 25 : cx + 25])
    assert not np.array_equal(moving[:40, :40], rest[:40, :40])


def test_noise_statistics_as_configured(calib, flat_cfg):
    K, dist, size = calib
    noise = flat_cfg.noise.model_copy(update={"read_sigma_dn": 2.0, "shot_dn": 0.1})
    for gain, mean in ((1.0, 100.0), (2.0, 200.0)):
        exposure = flat_cfg.exposure.model_copy(update={"gain": gain})
        cfg = flat_cfg.model_copy(update={"noise": noise, "exposure": exposure})
        r = CameraRenderer(K, dist, size, cfg, np.random.default_rng(1))
        a = r.render(_nadir()).astype(float)
        b = r.render(_nadir()).astype(float)
        sigma = math.sqrt(2.0**2 + 0.1 * mean + 1 / 12)  # + rounding
        assert abs(a.mean() - mean) < 0.05
        assert abs(a.std() - sigma) < 0.02 * sigma
        assert abs(np.corrcoef((a - mean).ravel(), (b - mean).ravel())[0, 1]) < 0.01  # fresh noise per frame
    # saturated pixels carry no noise; without noise the flat ground is exactly flat
    sat = flat_cfg.model_copy(update={"noise": noise, "exposure": flat_cfg.exposure.model_copy(update={"gain": 3.0})})
    assert (CameraRenderer(K, dist, size, sat, np.random.default_rng(1)).render(_nadir()) == 255).all()
    clean = CameraRenderer(K, dist, size, flat_cfg, np.random.default_rng(1)).render(_nadir())
    assert (clean == 100).all()


def test_exposure_gain_scales_brightness(calib, flat_cfg):
    K, dist, size = calib
    means = {}
    for gain in (1.0, 1.6):
        cfg = flat_cfg.model_copy(update={"exposure": flat_cfg.exposure.model_copy(update={"gain": gain})})
        means[gain] = CameraRenderer(K, dist, size, cfg, np.random.default_rng(0)).render(_nadir()).mean()
    assert abs(means[1.6] / means[1.0] - 1.6) < 0.005
    # with drift and steps on, each frame's brightness follows the exposure process's gain
    exp = flat_cfg.exposure.model_copy(update={"drift_sigma": 0.2, "step_rate_hz": 1.0, "step_sigma": 0.3})
    r = CameraRenderer(K, dist, size, flat_cfg.model_copy(update={"exposure": exp}), np.random.default_rng(3))
    ratios, gains = [], []
    for k in range(12):
        m = r.render(_nadir(t_s=k * 0.5)).astype(float).mean()
        gains.append(r.last_info.gain)
        if 100 * r.last_info.gain < 250:
            ratios.append(m / (100 * r.last_info.gain))
    assert np.ptp(gains) > 0.2
    assert np.abs(np.array(ratios) - 1).max() < 0.01


def test_exposure_process_statistics():
    cfg = RenderConfig().exposure.model_copy(
        update={"drift_sigma": 0.1, "drift_time_constant_s": 2.0, "step_rate_hz": 0.0}
    )
    p = ExposureProcess(cfg, np.random.default_rng(0))
    dt = 1 / 30
    g = np.log([p.gain_at(k * dt) for k in range(18000)])
    assert abs(g.std() - 0.1) < 0.015
    rho = np.corrcoef(g[:-1], g[1:])[0, 1]
    assert abs(rho - math.exp(-dt / 2.0)) < 0.005
    steps = cfg.model_copy(update={"drift_sigma": 0.0, "step_rate_hz": 0.5, "step_sigma": 0.3})
    p = ExposureProcess(steps, np.random.default_rng(1))
    g = np.log([p.gain_at(k * dt) for k in range(18000)])  # 600 s
    jumps = int((np.abs(np.diff(g)) > 1e-12).sum())
    assert abs(jumps - 300) < 4 * math.sqrt(300)
    assert abs(np.std(g[np.r_[True, np.abs(np.diff(g)) > 1e-12]]) - 0.3) < 0.05


def test_deterministic_for_a_seed(calib):
    K, dist, size = calib
    cfg = RenderConfig()
    bundle, _ = synthetic_bundle()
    worlds = pose_sequence(3, seed=4)
    frames = []
    for seed in (7, 7, 8):
        r = CameraRenderer(K, dist, size, cfg, np.random.default_rng(seed), bundle=bundle)
        frames.append([r.render(w) for w in worlds])
    assert all(np.array_equal(a, b) for a, b in zip(frames[0], frames[1]))
    assert not np.array_equal(frames[0][0], frames[2][0])
    # the scene (not the noise) follows scene_seed
    other = cfg.model_copy(update={"scene_seed": 1})
    c = np.array([0.0, 0.0, 2.0])
    w = RenderWorld(t_s=0.0, R_W_C=look_at(c, [1.0, 0.0, 0.0]), p_C_in_W=c, p_N_in_W=FAR, yaw_N_rad=0.0)
    a = CameraRenderer(K, dist, size, cfg.ideal(), np.random.default_rng(0)).render(w)
    b = CameraRenderer(K, dist, size, other.ideal(), np.random.default_rng(0)).render(w)
    assert np.abs(a.astype(int) - b).mean() > 5
    assert 60 < a.mean() < 170 and a.std() > 10  # textured ground of realistic contrast


def _supersampled(calib, ss: int, min_footprint_m: float = 0.0) -> CameraRenderer:
    K, dist, size = calib
    base = RenderConfig().ideal()
    cfg = base.model_copy(update={"optics": base.optics.model_copy(
        update={"ugv_supersample": ss, "ugv_supersample_min_footprint_m": min_footprint_m})})
    return CameraRenderer(K, dist, size, cfg, np.random.default_rng(0), bundle=synthetic_bundle()[0])


@pytest.mark.parametrize("height_m", [1.5, 3.0, 4.5])
def test_the_print_is_integrated_over_each_pixel(calib, height_m):
    """``optics.ugv_supersample``: 2 x 2 sub-pixels, each at its own footprint's mip level, averaged,
    come 3-4x closer to the pixel's area integral (approximated by 4 x 4) than one bilinear sample of
    a pixel-sized level; where a pixel covers less of the print than ``ugv_supersample_min_footprint_m``
    the UGV is sampled once per pixel."""
    R = np.array([[0.0, -1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
    world = RenderWorld(t_s=0.0, R_W_C=R, p_C_in_W=np.array([0.013, 0.021, height_m]), p_N_in_W=np.zeros(3),
                        yaw_N_rad=0.3)
    imgs, levels = {}, {}
    for ss in (1, 2, 4):
        r = _supersampled(calib, ss)
        imgs[ss] = r.render(world).astype(float)
        levels[ss], rect = r.last_info.ugv_level, r.last_info.ugv_rect
    assert levels[1] == levels[2] + 1 == levels[4] + 2 and levels[4] >= 0
    x0, y0, x1, y1 = rect
    err = {ss: float(np.abs(imgs[ss] - imgs[4])[y0:y1, x0:x1].mean()) for ss in (1, 2)}
    assert err[2] < 0.4 * err[1], err
    fp_m = height_m / calib[0][0, 0]  # ~ a pixel's footprint at the nadir
    assert np.array_equal(_supersampled(calib, 2, min_footprint_m=2.0 * fp_m).render(world), imgs[1].astype(np.uint8))
    assert np.array_equal(_supersampled(calib, 2, min_footprint_m=0.5 * fp_m).render(world), imgs[2].astype(np.uint8))
