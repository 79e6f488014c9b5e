"""Synthetic camera views of the bundle plane, for tests and the detector's benchmark only.

Not the simulator's renderer (``sim/render/`` is: ground, clutter, blur, exposure, latency). This is
the bundle's top view (``common.bundle.render_bundle_top_view``) seen through the plane homography
[r1 r2 t] of a known pose and the calibration's lens: for every pixel of a supersampled distorted
image, its ray (``undistortPoints``) meets N's plane z = 0 at (x, y) = H^-1 (x_n, y_n, 1) with
H = [r1 r2 t] (the columns of R_C_N for x_N, y_N, and p_N_in_C); the top view is sampled there
(``cv2.remap``), and the supersampled image is box-filtered down (``INTER_AREA``), so edges are
anti-aliased as a real sensor integrates light.

``camera_pose_looking_at`` places the camera for the accuracy grids: range, the angle between the
line of sight and N's normal (``view_tilt_deg``), and the angle between the line of sight and the
optical axis (``off_axis_deg``).
"""

from __future__ import annotations

import math

import numpy as np

from common.bundle import BundleConfig, bundle_extent_m, exact_px_per_m, render_bundle_top_view, top_view_px_from_N
from common.camera import CameraCalibration

_RAY_CACHE: dict[tuple, np.ndarray] = {}
_TOP_VIEW_CACHE: dict[tuple, tuple[np.ndarray, float]] = {}
MAX_TOP_VIEW_SIDE_PX = 6000


def _rays(calib: CameraCalibration, supersample: int, distort: bool) -> np.ndarray:
    """(H ss, W ss, 3) homogeneous normalized rays (x/z, y/z, 1) of the supersampled pixels."""
    key = (calib.K.tobytes(), calib.dist.tobytes() if distort else b"", calib.size, supersample)
    if key not in _RAY_CACHE:
        ss = supersample
        u = (np.arange(calib.width_px * ss) - (ss - 1) / 2.0) / ss  # low-res pixel coordinates
        v = (np.arange(calib.height_px * ss) - (ss - 1) / 2.0) / ss
        uu, vv = np.meshgrid(u, v)
        uv = np.stack([uu.ravel(), vv.ravel()], axis=1)
        if distort and np.any(calib.dist):
            xy = calib.undistort_normalized(uv)
        else:
            xy = (uv - [calib.cx_px, calib.cy_px]) / [calib.fx_px, calib.fy_px]
        rays = np.concatenate([xy, np.ones((len(xy), 1))], axis=1).reshape(len(v), len(u), 3)
        if len(_RAY_CACHE) > 8:
            _RAY_CACHE.clear()
        _RAY_CACHE[key] = rays
    return _RAY_CACHE[key]


def _top_view(bundle: BundleConfig, px_per_m: float, sigma_px: float) -> np.ndarray:
    """The top view as float32 in [0, 255], Gaussian-blurred by sigma_px (its own pixels)."""
    import cv2

    key = (bundle.model_dump_json(), px_per_m, sigma_px)
    if key not in _TOP_VIEW_CACHE:
        if len(_TOP_VIEW_CACHE) > 8:
            _TOP_VIEW_CACHE.clear()
        tv = render_bundle_top_view(bundle, px_per_m, margin_m=0.0).astype(np.float32)
        _TOP_VIEW_CACHE[key] = cv2.GaussianBlur(tv, (0, 0), sigma_px, borderType=cv2.BORDER_REPLICATE)
    return _TOP_VIEW_CACHE[key]


def synthetic_view(bundle: BundleConfig, calib: CameraCalibration, R_C_N: np.ndarray, p_N_in_C: np.ndarray, *,
                   distort: bool = True, supersample: int = 3, black: int = 30, white: int = 220,
                   background: int = 110, noise_sigma: float = 0.0, rng: np.random.Generator | None = None,
                   bgr: bool = False, px_per_m: float | None = None) -> np.ndarray:
    """The bundle seen by ``calib`` at pose (R_C_N (3, 3), p_N_in_C (3,) m): (H, W) uint8 mono8
    (or (H, W, 3) bgr8). Tags' black/white map to ``black``/``white`` grey levels, everything off
    the top view to ``background``; ``noise_sigma``: additive Gaussian noise (grey levels);
    ``px_per_m``: the top view's resolution (default: finer than the supersampled pixels)."""
    import cv2

    R_C_N = np.asarray(R_C_N, float)
    p = np.asarray(p_N_in_C, float).reshape(3)
    # Anti-aliasing: the top view is rendered finer than a supersampled pixel where the bundle is
    # nearest, and blurred with a Gaussian of 0.7 supersampled pixels where it is farthest, so the
    # scene is band-limited before it is point-sampled; the supersampled image is then box-filtered.
    # The point spread is symmetric, so edges keep their positions (without the blur, edges snap to
    # 1/supersample px: a fixture bias of up to ~0.2 px at 5 m, measured).
    hx, hy = bundle_extent_m(bundle)
    corners_N = np.array([[-hx, -hy, 0.0], [hx, -hy, 0.0], [hx, hy, 0.0], [-hx, hy, 0.0]])
    depths = (corners_N @ R_C_N.T + p)[:, 2]
    z_min, z_max = max(0.05, float(depths.min())), max(0.05, float(depths.max()))
    half = max(hx, hy)
    if px_per_m is None:
        px_per_m = min(1.5 * calib.fx_px * supersample / z_min, MAX_TOP_VIEW_SIDE_PX / (2 * half))
        # every cell edge on a pixel edge (a binary top view snaps edges to its pixels otherwise)
        px_per_m = exact_px_per_m(bundle, float(2 ** (math.floor(4 * math.log2(px_per_m)) / 4)))
    px_per_m = min(px_per_m, MAX_TOP_VIEW_SIDE_PX / (2 * half))
    sigma_tv_px = 0.7 * z_max / (calib.fx_px * supersample) * px_per_m
    sigma_tv_px = float(2 ** (round(4 * math.log2(max(sigma_tv_px, 0.3))) / 4))
    tv = _top_view(bundle, px_per_m, sigma_tv_px)
    tv_levels = (black + tv * ((white - black) / 255.0)).astype(np.float32)

    H = np.column_stack([R_C_N[:, 0], R_C_N[:, 1], p])  # (x_n, y_n, 1) ~ H (x, y, 1)
    H_tv = top_view_px_from_N(tv.shape, px_per_m) @ np.linalg.inv(H)
    rays = _rays(calib, supersample, distort)
    m = rays @ H_tv.T
    w = m[..., 2]  # = 1 / depth of the plane point: > 0 where the ray meets it in front
    with np.errstate(divide="ignore", invalid="ignore"):
        map_x = np.where(w > 1e-12, m[..., 0] / w, -1e6).astype(np.float32)
        map_y = np.where(w > 1e-12, m[..., 1] / w, -1e6).astype(np.float32)
    hi = cv2.remap(tv_levels, map_x, map_y, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT,
                   borderValue=float(background))
    img = cv2.resize(hi, calib.size, interpolation=cv2.INTER_AREA) if supersample > 1 else hi
    if noise_sigma > 0:
        rng = rng or np.random.default_rng()
        img = img + rng.normal(0.0, noise_sigma, img.shape)
    img = np.clip(np.round(img), 0, 255).astype(np.uint8)
    if bgr:
        img = cv2.cvtColor(img, cv2.COLOR_GRAY2BGR)
    return img


def _axis_angle(axis: np.ndarray, angle: float) -> np.ndarray:
    import cv2

    n = np.linalg.norm(axis)
    if n < 1e-12 or angle == 0.0:
        return np.eye(3)
    return cv2.Rodrigues(np.asarray(axis, float) / n * angle)[0]


def camera_pose_looking_at(range_m: float, view_tilt_deg: float = 0.0, view_azimuth_deg: float = 0.0,
                           off_axis_deg: float = 0.0, off_axis_dir_deg: float = 0.0,
                           roll_deg: float = 0.0, target_in_N: np.ndarray | None = None
                           ) -> tuple[np.ndarray, np.ndarray]:
    """(R_C_N, p_N_in_C) of a camera ``range_m`` from ``target_in_N`` (default N's origin).

    view_tilt_deg: angle between the line of sight and N's +z (0: straight down), toward
    ``view_azimuth_deg`` (measured in N's plane from +x); roll_deg: the camera turned about the line
    of sight (0: N's +x is image right when looking straight down); off_axis_deg: the camera turned
    so the target appears this far off the optical axis, toward ``off_axis_dir_deg`` in the image
    (0: right, 90: down).
    """
    t, a = math.radians(view_tilt_deg), math.radians(view_azimuth_deg)
    target = np.zeros(3) if target_in_N is None else np.asarray(target_in_N, float)
    R_N_C0 = np.diag([1.0, -1.0, -1.0])  # looking down, N's +x image right
    R_N_C0 = R_N_C0 @ _axis_angle(np.array([0.0, 0.0, 1.0]), math.radians(roll_deg))
    R_tilt = _axis_angle(np.array([-math.sin(a), math.cos(a), 0.0]), t)
    R_N_C = R_tilt @ R_N_C0
    cam_in_N = target + range_m * np.array([math.sin(t) * math.cos(a), math.sin(t) * math.sin(a), math.cos(t)])
    al, ph = math.radians(off_axis_deg), math.radians(off_axis_dir_deg)
    d = np.array([math.sin(al) * math.cos(ph), math.sin(al) * math.sin(ph), math.cos(al)])
    R_C1_C0 = _axis_angle(np.cross([0.0, 0.0, 1.0], d), al)  # maps e_z (the target) to d
    R_C_N = R_C1_C0 @ R_N_C.T
    p_N_in_C = -R_C_N @ cam_in_N
    return R_C_N, p_N_in_C
