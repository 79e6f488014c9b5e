"""The calibrated lens, inverted: every output pixel's undistorted ray (OpenCV's model).

A pixel (u, v) (OpenCV convention: pixel centres at integer coordinates) sees the ray
C-direction [x, y, 1] where distort(x, y) = K^-1 [u, v, 1] in OpenCV's model with up to 8
coefficients (k1 k2 p1 p2 [k3 [k4 k5 k6]]): exactly what ``cv2.projectPoints`` inverts. The
inversion is a damped Newton iteration per pixel, computed once per calibration; a pixel is
valid when it converged on the lens's monotone branch (inside the radius where the radial
distortion still grows), otherwise the renderer draws it black (outside the lens's image).
"""

from __future__ import annotations

import math

import numpy as np


def check_calibration(
    K: np.ndarray, dist: np.ndarray | None, size: tuple[int, int]
) -> tuple[np.ndarray, np.ndarray, tuple[int, int]]:
    """Validate and normalise (K (3, 3), dist (8,) float64 zero-padded, (width, height)); a
    ValueError names what is wrong."""
    K = np.asarray(K, dtype=float)
    if K.shape != (3, 3) or not np.all(np.isfinite(K)):
        raise ValueError(f"K must be a finite (3, 3) matrix, got shape {K.shape}")
    if K[0, 0] <= 0 or K[1, 1] <= 0 or K[2, 2] != 1.0 or K[1, 0] != 0 or K[2, 0] != 0 or K[2, 1] != 0:
        raise ValueError("K must be [[fx, s, cx], [0, fy, cy], [0, 0, 1]] with fx, fy > 0")
    d = np.zeros(8)
    if dist is not None:
        dv = np.asarray(dist, dtype=float).ravel()
        if dv.size not in (0, 4, 5, 8) or not np.all(np.isfinite(dv)):
            raise ValueError(f"dist must hold 4, 5 or 8 finite coefficients (OpenCV), got {dv.size}")
        d[: dv.size] = dv
    try:
        w, h = int(size[0]), int(size[1])
    except (TypeError, ValueError, IndexError):
        raise ValueError(f"size must be (width, height), got {size!r}") from None
    if w < 16 or h < 16 or w > 8192 or h > 8192:
        raise ValueError(f"image size must be 16..8192 px per side, got {w}x{h}")
    return K, d, (w, h)


def distort(x: np.ndarray, y: np.ndarray, d: np.ndarray):
    """OpenCV's distortion of normalised coordinates; returns (xd, yd, J) with J = (a, b, c, e)
    the Jacobian [[a, b], [c, e]] of (xd, yd) w.r.t. (x, y)."""
    k1, k2, p1, p2, k3, k4, k5, k6 = d
    r2 = x * x + y * y
    num = 1 + r2 * (k1 + r2 * (k2 + r2 * k3))
    den = 1 + r2 * (k4 + r2 * (k5 + r2 * k6))
    rad = num / den
    dnum = k1 + r2 * (2 * k2 + 3 * k3 * r2)
    dden = k4 + r2 * (2 * k5 + 3 * k6 * r2)
    drad = (dnum * den - num * dden) / (den * den)  # d rad / d r2
    xy = x * y
    xd = x * rad + 2 * p1 * xy + p2 * (r2 + 2 * x * x)
    yd = y * rad + p1 * (r2 + 2 * y * y) + 2 * p2 * xy
    a = rad + 2 * x * x * drad + 2 * p1 * y + 6 * p2 * x
    b = 2 * xy * drad + 2 * p1 * x + 2 * p2 * y
    c = 2 * xy * drad + 2 * p1 * x + 2 * p2 * y
    e = rad + 2 * y * y * drad + 6 * p1 * y + 2 * p2 * x
    return xd, yd, (a, b, c, e)


def monotone_radius(d: np.ndarray, r_max: float = 20.0) -> float:
    """Largest undistorted radius up to which r * radial(r) keeps growing (the lens's branch)."""
    r = np.linspace(0.0, r_max, 20001)
    xd, _, _ = distort(r, np.zeros_like(r), np.concatenate([d[:2], [0.0, 0.0], d[4:]]))
    grows = np.diff(xd) > 0
    if grows.all():
        return r_max
    return float(r[int(np.argmin(grows))])


def undistort_pixels(u: np.ndarray, v: np.ndarray, K: np.ndarray, d: np.ndarray, iterations: int = 60):
    """Undistorted normalised coordinates (x, y) of pixels (u, v) (any shape, float64) and a
    validity mask (converged to < 1e-10 and on the monotone branch)."""
    Kinv = np.linalg.inv(K)
    xd = Kinv[0, 0] * u + Kinv[0, 1] * v + Kinv[0, 2]
    yd = Kinv[1, 1] * v + Kinv[1, 2]
    x, y = xd.copy(), yd.copy()
    if not np.any(d):
        return x, y, np.ones(x.shape, bool)
    shape = x.shape
    x, y, xd, yd = x.ravel(), y.ravel(), xd.ravel(), yd.ravel()
    act = np.arange(x.size)  # points still iterating
    for _ in range(iterations):
        xa, ya = x[act], y[act]
        fx, fy, (a, b, c, e) = distort(xa, ya, d)
        rx, ry = fx - xd[act], fy - yd[act]
        det = a * e - b * c
        safe = np.where(np.abs(det) > 1e-12, det, 1e-12)
        dx = (e * rx - b * ry) / safe
        dy = (-c * rx + a * ry) / safe
        # damping: a step never longer than half the current radius + 0.1
        lim = 0.5 * np.sqrt(xa * xa + ya * ya) + 0.1
        n = np.sqrt(dx * dx + dy * dy)
        scale = np.where(n > lim, lim / np.maximum(n, 1e-300), 1.0)
        x[act] = xa - dx * scale
        y[act] = ya - dy * scale
        act = act[(np.abs(rx) + np.abs(ry) > 1e-13) | (scale < 1.0)]
        if act.size == 0:
            break
    x, y, xd, yd = x.reshape(shape), y.reshape(shape), xd.reshape(shape), yd.reshape(shape)
    fx, fy, (a, b, c, e) = distort(x, y, d)
    res = np.abs(fx - xd) + np.abs(fy - yd)
    r_ok = monotone_radius(d)
    valid = (res < 1e-10) & (a * e - b * c > 0) & (np.sqrt(x * x + y * y) < r_ok) & np.isfinite(x) & np.isfinite(y)
    return np.where(valid, x, 0.0), np.where(valid, y, 0.0), valid


def pixel_rays(K: np.ndarray, d: np.ndarray, size: tuple[int, int], scale: int = 1) -> tuple[np.ndarray, np.ndarray]:
    """Undistorted (x, y) of every pixel: (H, W, 2) float32, and the valid mask (H, W) bool.
    scale > 1: of a grid at 1/scale resolution, whose pixel (i, j) covers full-resolution pixels
    [scale j, scale (j + 1)) (its centre at scale j + (scale - 1) / 2), (ceil(H / scale), ...)."""
    w, h = size
    off = (scale - 1) / 2.0
    u, v = np.meshgrid(np.arange(math.ceil(w / scale)) * scale + off, np.arange(math.ceil(h / scale)) * scale + off)
    x, y, ok = undistort_pixels(u, v, K, d)
    return np.ascontiguousarray(np.dstack([x, y]).astype(np.float32)), ok


def coarse_rays(K: np.ndarray, d: np.ndarray, size: tuple[int, int], step: int) -> np.ndarray:
    """Undistorted (x, y) on the coarse grid the ground map is interpolated from, (hc + 2,
    wc + 2, 2) float64: sample (i, j) sits at pixel ((j - 1) step + (step - 1) / 2, (i - 1) step +
    (step - 1) / 2), i.e. cv2.resize by ``step`` of this grid, cropped by ``step``, lands on the
    pixel grid. Samples outside the lens's valid field are extrapolated from their neighbours."""
    w, h = size
    wc, hc = math.ceil(w / step), math.ceil(h / step)
    pu = (np.arange(wc + 2) - 1) * step + (step - 1) / 2.0
    pv = (np.arange(hc + 2) - 1) * step + (step - 1) / 2.0
    u, v = np.meshgrid(pu, pv)
    x, y, ok = undistort_pixels(u, v, K, d)
    xy = np.dstack([x, y])
    if not ok.all():
        xy = _fill_invalid(xy, ok)
    return xy


def _fill_invalid(xy: np.ndarray, ok: np.ndarray) -> np.ndarray:
    """Give invalid samples their nearest valid sample's value (those pixels are drawn black;
    this only keeps the interpolated ground map finite and smooth near them)."""
    if not ok.any():
        return np.zeros_like(xy)
    from scipy.ndimage import distance_transform_edt

    _, (ii, jj) = distance_transform_edt(~ok, return_indices=True)
    return xy[ii, jj]
