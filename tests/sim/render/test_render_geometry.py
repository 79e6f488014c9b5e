"""Geometry: a rendered texture point lands where the calibrated projection puts it."""

import math

import cv2
import numpy as np
import pytest

from common.rotations import quat_from_axis_angle, quat_to_rot, rot_z
from sim.render.bench import look_at
from sim.render.renderer import CameraRenderer
from sim.render.world import RenderWorld


def _project(P_W, world, K, dist):
    R_C_W = world.R_W_C.T
    rvec, _ = cv2.Rodrigues(R_C_W)
    uv, _ = cv2.projectPoints(np.asarray(P_W, float), rvec, -R_C_W @ world.p_C_in_W, K, dist)
    return uv.reshape(-1, 2)


WHITE_DN = 205.0  # the print's white (RenderConfig.ugv.bundle_white_dn)


def _centroid(img, uv, half=12):
    """Dark-weighted centroid of a dot (on white) around uv (px)."""
    u0, v0 = int(round(uv[0])), int(round(uv[1]))
    win = img[v0 - half : v0 + half + 1, u0 - half : u0 + half + 1].astype(float)
    wgt = np.clip(WHITE_DN - 2.0 - win, 0, None)
    yy, xx = np.mgrid[-half : half + 1, -half : half + 1]
    return np.array([u0 + (wgt * xx).sum() / wgt.sum(), v0 + (wgt * yy).sum() / wgt.sum()])


def _find_dots(img, uv):
    """Centroids of the dots expected at uv (k, 2), each in a window that holds only it."""
    gap = np.linalg.norm(uv[:, None] - uv[None], axis=2) + np.eye(len(uv)) * 1e9
    half = int(min(12, 0.45 * gap.min()))
    return np.array([_centroid(img, p, half) for p in uv])


def _world(p_N, yaw, cam_offset, look_offset, roll_rad):
    p_N = np.asarray(p_N, float)
    c = p_N + np.asarray(cam_offset, float)
    R = look_at(c, p_N + np.asarray(look_offset, float)) @ quat_to_rot(quat_from_axis_angle([0, 0, 1], roll_rad))
    return RenderWorld(t_s=0.0, R_W_C=R, p_C_in_W=c, p_N_in_W=p_N, yaw_N_rad=yaw)


def _dots_in_W(dots_N, world):
    return world.p_N_in_W + dots_N @ rot_z(world.yaw_N_rad).T


@pytest.mark.parametrize("map_step_px, ground_downsample", [(8, 1), (1, 1), (8, 2)])
def test_rendered_dots_land_on_the_calibrated_projection(calib, dots, flat_cfg, map_step_px, ground_downsample):
    K, dist, size = calib
    tex, dots_N = dots
    cfg = flat_cfg.model_copy(update={"map_step_px": map_step_px, "ground_downsample": ground_downsample})
    r = CameraRenderer(K, dist, size, cfg, np.random.default_rng(0), bundle=tex)
    # tilted, rolled, off-centre (the dots reach the distorted periphery), several UGV poses
    r_max = 0.0
    for world in (
        _world([3.0, -2.0, 0.0], 0.7, [0.1, -0.1, 0.5], [0.3, 0.2, 0.0], math.radians(20)),
        _world([3.35, -2.2, 0.0], 1.9, [0.2, 0.1, 0.4], [-0.25, -0.15, 0.0], math.radians(-35)),
        _world([3.35, -2.2, 0.0], -0.4, [0.9, -0.7, 1.0], [0.2, 0.1, 0.0], math.radians(10)),
    ):
        img = r.render(world)
        uv = _project(_dots_in_W(dots_N, world), world, K, dist)
        inside = (uv[:, 0] > 13) & (uv[:, 0] < size[0] - 14) & (uv[:, 1] > 13) & (uv[:, 1] < size[1] - 14)
        assert inside.sum() >= 12
        err = np.linalg.norm(_find_dots(img, uv[inside]) - uv[inside], axis=1)
        assert err.max() < 0.5, err
        r_max = max(r_max, np.hypot((uv[inside, 0] - K[0, 2]) / K[0, 0], (uv[inside, 1] - K[1, 2]) / K[1, 1]).max())
    # dots reached the periphery, where the lens moves points by several px: the check is not trivial
    assert r_max > 0.9


def test_the_ugv_moves_the_bundle_as_the_projection_says(calib, dots, flat_cfg):
    K, dist, size = calib
    tex, dots_N = dots
    r = CameraRenderer(K, dist, size, flat_cfg, np.random.default_rng(0), bundle=tex)
    cam = np.array([1.0, 0.0, 2.0])
    R = look_at(cam, [0.0, 0.0, 0.0])
    moves = []
    for p_N, yaw in (([0.0, 0.0, 0.0], 0.0), ([0.4, -0.25, 0.0], 0.5)):
        world = RenderWorld(t_s=0.0, R_W_C=R, p_C_in_W=cam, p_N_in_W=np.array(p_N), yaw_N_rad=yaw)
        img = r.render(world)
        uv = _project(_dots_in_W(dots_N, world), world, K, dist)
        found = _find_dots(img, uv)
        assert np.abs(found - uv).max() < 0.5
        moves.append(found)
    assert np.linalg.norm(moves[1] - moves[0], axis=1).min() > 20.0  # it did move, by tens of px


@pytest.mark.parametrize("ground_downsample", [1, 2])
def test_sky_above_the_horizon_ground_below(calib, flat_cfg, ground_downsample):
    K, dist, size = calib
    cfg = flat_cfg.model_copy(update={"ground_downsample": ground_downsample})
    r = CameraRenderer(K, dist, size, cfg, np.random.default_rng(0))
    c = np.array([0.0, 0.0, 1.5])
    R = look_at(c, [10.0, 0.0, 1.5 + 10 * math.tan(math.radians(10))])  # 10 deg up: horizon below the centre
    img = r.render(RenderWorld(t_s=0.0, R_W_C=R, p_C_in_W=c, p_N_in_W=np.array([50.0, 50, 0]), yaw_N_rad=0.0))
    rays = r._rays.reshape(-1, 2).astype(float)
    m = np.concatenate([rays, np.ones((rays.shape[0], 1))], 1)
    sin_e = (m @ R.T)[:, 2] / np.linalg.norm(m, axis=1)
    flat = img.reshape(-1).astype(float)
    sky = sin_e > math.sin(math.radians(1.0))
    ground = sin_e < -math.sin(math.radians(5.0))
    assert sky.mean() > 0.3 and ground.mean() > 0.2
    s = cfg.sky
    expect = s.horizon_dn + (s.zenith_dn - s.horizon_dn) * (
        1 - np.exp(-sin_e[sky] / math.sin(math.radians(s.gradient_elevation_deg)))
    )
    assert np.abs(flat[sky] - expect).max() < 3.0
    # below: the (uniform 100 DN) ground, hazed toward the horizon only far away
    near_ground = sin_e < -math.sin(math.radians(20.0))
    assert np.abs(flat[near_ground] - 100.0).max() <= 1.0
    assert flat[ground].mean() < 0.5 * (100.0 + s.horizon_dn)
    # the horizon is curved by the lens, but the sky/ground split follows the rays
    mid = np.abs(sin_e) < math.sin(math.radians(0.3))
    assert 100.0 < flat[mid].mean() < s.horizon_dn + 1


def test_invalid_lens_field_is_black():
    K = np.array([[241.0, 0, 319.5], [0, 228.0, 239.5], [0, 0, 1]])
    dist = np.array([-0.3, 0.1, 0.001, -0.001, -0.015])  # folds over before the image corners
    from sim.config import RenderConfig

    r = CameraRenderer(K, dist, (640, 480), RenderConfig().ideal(), np.random.default_rng(0))
    c = np.array([0.0, 0.0, 2.0])
    img = r.render(RenderWorld(t_s=0.0, R_W_C=look_at(c, [0.5, 0.0, 0.0]), p_C_in_W=c, p_N_in_W=np.zeros(3),
                               yaw_N_rad=0.0))
    assert img[0, 0] == 0 and img[-1, -1] == 0 and img[240, 320] > 0
