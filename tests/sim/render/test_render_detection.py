"""A real AprilTag detector on rendered frames: it finds the tags from 1 m to 5 m with noise
and blur on, at the corners the projection predicts, and never finds one in the ground."""

import math

import cv2
import numpy as np
import pytest

from sim.config import RenderConfig
from sim.render.bench import look_at
from sim.render.renderer import CameraRenderer
from sim.render.textures import _decoy_ok, ground_tile, synthetic_bundle
from sim.render.world import RenderWorld


def _detector():
    """OpenCV's detector with sub-pixel corners (as the project's perception uses it). Its default
    minMarkerDistanceRate (0.125) groups the big tag with the outline of the white sheet it is
    printed on once the sheet lies on the UGV's dark plate, and keeps the wrong one: 0.05 here."""
    params = cv2.aruco.DetectorParameters()
    params.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_SUBPIX
    params.minMarkerDistanceRate = 0.05
    return cv2.aruco.ArucoDetector(cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_APRILTAG_36h11), params)


@pytest.fixture(scope="module")
def tags():
    return synthetic_bundle()


@pytest.mark.parametrize(
    "range_m, elevation_deg, roll_deg",
    [(1.0, 70, 10), (2.0, 55, -20), (3.0, 45, 15), (4.0, 60, 0), (5.0, 50, -10)],
)
def test_the_detector_finds_the_tags_from_1_to_5_m(calib, tags, range_m, elevation_deg, roll_deg):
    K, dist, size = calib
    bundle, corners_N = tags
    cfg = RenderConfig()  # noise, PSF, exposure drift and motion blur on
    r = CameraRenderer(K, dist, size, cfg, np.random.default_rng(int(range_m * 10)), bundle=bundle)
    p_N = np.array([12.0, -3.0, 0.0])
    yaw = 0.4
    el, az = math.radians(elevation_deg), 2.0
    c = p_N + range_m * np.array([math.cos(el) * math.cos(az), math.cos(el) * math.sin(az), math.sin(el)])
    roll = math.radians(roll_deg)
    Rz = np.array([[math.cos(roll), -math.sin(roll), 0], [math.sin(roll), math.cos(roll), 0], [0, 0, 1]])
    R = look_at(c, p_N + [0.1, -0.05, 0.0]) @ Rz
    # flying at 3 m/s, turning at 0.3 rad/s, the UGV at 2.5 m/s: a few px of blur
    v_N = np.array([2.5 * math.cos(yaw), 2.5 * math.sin(yaw), 0])
    world = RenderWorld(t_s=1.0, R_W_C=R, p_C_in_W=c, p_N_in_W=p_N, yaw_N_rad=yaw, v_C_in_W=np.array([3.0, 0.0, 0.0]),
                        omega_C_in_C=np.array([0.3, -0.2, 0.1]), v_N_in_W=v_N)
    img = r.render(world)
    assert math.hypot(*r.last_info.ground_streak_px) > 0.5
    corners, ids, _ = _detector().detectMarkers(img)
    found = {} if ids is None else {int(i): c.reshape(4, 2) for i, c in zip(ids.ravel(), corners)}
    assert 0 in found, f"big tag not found at {range_m} m"
    assert set(found) <= {0, 1, 2, 3, 4}
    if range_m <= 1.0:
        assert len(found) >= 4
    R_C_W = R.T
    rvec, _ = cv2.Rodrigues(R_C_W)
    Rn = np.array([[math.cos(yaw), -math.sin(yaw), 0], [math.sin(yaw), math.cos(yaw), 0], [0, 0, 1]])
    errs = {}
    for tag_id, uv in found.items():
        P_W = p_N + corners_N[tag_id] @ Rn.T
        expect, _ = cv2.projectPoints(P_W, rvec, -R_C_W @ c, K, dist)
        err = np.linalg.norm(uv - expect.reshape(4, 2), axis=1).max()
        errs[tag_id] = err
    # the same corners in the same order (a mirrored or turned tag would be off by its side);
    # ~1 px is the detector's corner accuracy on small, blurred tags (the geometry itself is
    # exact to < 0.1 px: test_render_geometry)
    assert max(errs.values()) < 2.0, errs  # same corners, same order: not mirrored, not rotated


def test_decoy_bits_are_far_from_every_code():
    d = cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_APRILTAG_36h11)
    code = cv2.aruco.generateImageMarker(d, 17, 8)[1:-1, 1:-1] > 127
    assert not _decoy_ok(code) and not _decoy_ok(np.rot90(code))
    near = code.copy()
    near.flat[[0, 7, 20, 33, 35]] ^= True  # 5 bit errors: correctable, so no decoy
    assert not _decoy_ok(near)
    rng = np.random.default_rng(0)
    ok = [_decoy_ok(rng.uniform(size=(6, 6)) < 0.5) for _ in range(300)]
    assert 0.5 < np.mean(ok) < 1.0  # most random patterns qualify, not all


def test_the_ground_and_its_decoys_never_read_as_tags(calib):
    K, dist, size = calib
    cfg = RenderConfig()
    det = _detector()
    tile = ground_tile(cfg.ground, cfg.clutter, cfg.scene_seed)
    for scale in (1.0, 0.5):
        img = cv2.resize(tile, None, fx=scale, fy=scale, interpolation=cv2.INTER_AREA)
        _, ids, rejected = det.detectMarkers(img)
        assert ids is None or len(ids) == 0
        assert len(rejected) > 5  # there are tag-like candidates: the decoys are distractors
    r = CameraRenderer(K, dist, size, cfg, np.random.default_rng(0))
    rng = np.random.default_rng(5)
    for k in range(6):
        c = np.array([rng.uniform(-30, 30), rng.uniform(-30, 30), rng.uniform(1.0, 5.0)])
        target = c + [rng.uniform(-3, 3), rng.uniform(-3, 3), -c[2]]
        w = RenderWorld(t_s=k / 30, R_W_C=look_at(c, target), p_C_in_W=c, p_N_in_W=c + [200.0, 0, -c[2]], yaw_N_rad=0.0)
        _, ids, _ = det.detectMarkers(r.render(w))
        assert ids is None or len(ids) == 0
