"""Sub-pixel tag corners from the tag's four edges (the AprilTag way), lens distortion included.

``cv2.cornerSubPix`` is made for checkerboard X-corners; on the L-shaped outer corners of a tag it
is pulled inward by 0.2-0.6 px (more with optical blur) -- at 5 m, where the 0.5 m tag spans 24 px,
that is a 2-5 % range error. Here every side of the black border is located instead:

1. profiles across each side are placed in the tag's own cell coordinates (through the homography
   of the initial corners, so perspective is respected): from the middle of the white quiet zone
   (half a cell outside) to the middle of the black border (half a cell inside), a cell clear of
   the corners (blur rounds them); they are sampled bilinearly (``cv2.remap``);
2. coarse: where a profile crosses the mid level between the side's black and white levels (the
   medians of the profiles' extremes); fine: with the profile re-centred there, the edge from the
   profile's area (its far end minus its white length, trapezoidal): exact for a pixel-integrated
   edge whatever its sub-pixel phase, where the crossing alone is off by up to ~0.1 px, and
   unbiased under any symmetric blur;
3. the edge points are undistorted (the sides are straight in the pinhole image, not in the
   distorted one), a line is fitted to each side (total least squares, once more without the
   points off by more than 3 median deviations), neighbouring lines are intersected, and the
   corners are distorted back into the image.

A tag whose cells are narrower than ``min_cell_px`` across any edge (on average along it: far,
foreshortened tags, where the fits were measured 0.7 px off), a side with
too few valid profiles or too little contrast, or whose edge points scatter about their line by
more than ``max_line_rms_cells`` of a cell, or a corner that moves further than
``max_shift_cells`` of a cell (at least ``min_shift_px``, at most ``max_shift_px``), leaves the
tag's corners as they were (None: the caller counts it).
"""

from __future__ import annotations

import math

import numpy as np

from common.camera import CameraCalibration

# per side k (corner k -> corner k+1, TL TR BR BL): start, direction along the side, inward normal,
# in cell coordinates (a right, b down; corners TL (0,0) TR (8,0) BR (8,8) BL (0,8))
_SIDES = (
    ((0.0, 0.0), (1.0, 0.0), (0.0, 1.0)),
    ((8.0, 0.0), (0.0, 1.0), (-1.0, 0.0)),
    ((8.0, 8.0), (-1.0, 0.0), (0.0, -1.0)),
    ((0.0, 8.0), (0.0, -1.0), (1.0, 0.0)),
)


def refine_tag_corners(gray: np.ndarray, corners_px: np.ndarray, calib: CameraCalibration, **kw) -> np.ndarray | None:
    """Refined (4, 2) corners (distorted px, TL TR BR BL, clockwise in the image) of one tag, or
    None when the edges cannot be located. gray: (H, W) uint8; corners_px: (4, 2) initial corners."""
    out, ok = EdgeRefiner(calib, **kw).refine(gray, np.asarray(corners_px, np.float64).reshape(1, 4, 2))
    return out[0] if ok[0] else None


def refine_corners(gray: np.ndarray, corners_px: np.ndarray, calib: CameraCalibration, **kw
                   ) -> tuple[np.ndarray, np.ndarray]:
    """All tags at once: corners_px (T, 4, 2) -> (refined (T, 4, 2), ok (T,) bool)."""
    return EdgeRefiner(calib, **kw).refine(gray, corners_px)


class EdgeRefiner:
    """``refine(gray, corners (T, 4, 2)) -> (corners (T, 4, 2), ok (T,))``: all tags in one pass of
    array operations (the geometry that does not depend on the image is computed once, here).
    Where ok is False the input corners are returned."""

    def __init__(self, calib: CameraCalibration, *, samples_per_side: int = 16, profile_half_cells: float = 0.5,
                 step_px: float = 0.1, corner_clearance_cells: float = 1.0, min_contrast: float = 10.0,
                 max_shift_cells: float = 0.6, min_shift_px: float = 1.5, max_shift_px: float = 3.0,
                 min_cell_px: float = 1.6, max_line_rms_cells: float = 0.045, cells: int = 8):
        self.calib = calib
        self.min_cell_px = min_cell_px
        self.max_line_rms_cells = max_line_rms_cells
        self.n = samples_per_side
        self.half_cells = profile_half_cells
        self.step_px = step_px
        self.min_contrast = min_contrast
        self.max_shift = (max_shift_cells, min_shift_px, max_shift_px)
        self.square = np.array([[0.0, 0.0], [cells, 0.0], [cells, cells], [0.0, cells]], np.float32)
        t = np.linspace(corner_clearance_cells, cells - corner_clearance_cells, samples_per_side)
        starts, dirs, inward = (np.array(x) for x in zip(*_SIDES))       # (4, 2) each
        on_side = starts[:, None, :] + t[None, :, None] * dirs[:, None, :]  # (4, n, 2) cell coords
        ends = np.stack([on_side + profile_half_cells * inward[:, None, :],  # black end (inside)
                         on_side - profile_half_cells * inward[:, None, :]])  # white end (quiet zone)
        self.hom = np.concatenate([ends, np.ones(ends.shape[:-1] + (1,))], axis=-1)  # (2, 4, n, 3)
        self.Kinv = np.linalg.inv(calib.K)
        self.prev = np.array([3, 0, 1, 2])                                # side k-1 of corner k
        self._frac: dict[int, tuple[np.ndarray, np.ndarray]] = {}

    def _fractions(self, m: int):
        if m not in self._frac:
            f = np.linspace(0.0, 1.0, m)
            self._frac[m] = (f, f.astype(np.float32)[None, :, None])
        return self._frac[m]

    def refine(self, gray: np.ndarray, corners_px: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        import cv2

        c = np.asarray(corners_px, np.float64).reshape(-1, 4, 2)
        T, n = len(c), self.n
        ok = np.ones(T, bool)
        if T == 0:
            return c.copy(), ok
        sides = c[:, [1, 2, 3, 0]] - c
        ok &= np.min(np.sqrt(np.sum(sides * sides, axis=2)), axis=1) >= 4.0
        H = np.array([cv2.getPerspectiveTransform(self.square, ci.astype(np.float32)) for ci in c])
        img_h = np.einsum("tij,eskj->teski", H, self.hom)                  # (T, 2, 4, n, 3)
        img_pts = img_h[..., :2] / img_h[..., 2:3]
        p_in, p_out = img_pts[:, 0], img_pts[:, 1]                         # (T, 4, n, 2)
        span = p_out - p_in
        length = np.sqrt(np.sum(span * span, axis=-1))                      # (T, 4, n) px
        # a cell narrower than min_cell_px across an edge: the profile cannot reach both plateaus
        ok &= np.all(length.mean(axis=2) >= self.min_cell_px * 2.0 * self.half_cells, axis=1)
        length = np.maximum(length, 1e-6)
        u = span / length[..., None]
        m = int(min(max(math.ceil(float(length.max()) / self.step_px), 10), 32)) + 1
        frac_t, frac32 = self._fractions(m)
        span32 = span.reshape(-1, 1, 2).astype(np.float32)
        half_n = n // 2

        def profiles(start: np.ndarray) -> np.ndarray:
            pts = start.reshape(-1, 1, 2).astype(np.float32) + frac32 * span32   # (T 4 n, m, 2)
            return cv2.remap(gray, pts[..., 0], pts[..., 1], cv2.INTER_LINEAR,
                             borderMode=cv2.BORDER_REPLICATE).astype(np.float64).reshape(T, 4, n, m)

        def levels(prof: np.ndarray):
            e = np.partition(prof[..., [0, -1]], half_n, axis=2)[:, :, half_n]   # medians (T, 4, 2)
            return e[..., 0], e[..., 1], np.all(e[..., 1] - e[..., 0] >= self.min_contrast, axis=1)

        # coarse: the crossing of the mid level nearest the profile's centre; levels from each
        # profile's extremes (its ends may still lie off the border / quiet zone when the start
        # corners are a pixel off on a small tag)
        prof = profiles(p_in)
        ext = np.partition(np.stack([prof.min(axis=-1), prof.max(axis=-1)], axis=-1), half_n, axis=2)[:, :, half_n]
        black, white = ext[..., 0], ext[..., 1]
        ok &= np.all(white - black >= self.min_contrast, axis=1)
        level = 0.5 * (black + white)
        above = prof > level[..., None, None]
        change = above[..., 1:] & ~above[..., :-1]
        score = np.where(change, np.abs(np.arange(m - 1) + 0.5 - (m - 1) / 2.0), np.inf)
        j = np.argmin(score, axis=-1)[..., None]
        valid = np.isfinite(np.take_along_axis(score, j, axis=-1)[..., 0])
        p0 = np.take_along_axis(prof, j, axis=-1)[..., 0]
        p1 = np.take_along_axis(prof, j + 1, axis=-1)[..., 0]
        frac = np.clip((level[..., None] - p0) / np.where(p1 != p0, p1 - p0, 1.0), 0.0, 1.0)
        s_cross = (j[..., 0] + frac) * (length / (m - 1))                    # px from the black end
        # fine: the same profile shifted to put the crossing in its middle, edge from its area (the
        # first profile serves when every crossing is already 1.5 px or more from both ends)
        shift = s_cross - 0.5 * length
        if np.all(0.5 * length - np.abs(shift) >= 1.5):
            shift = np.zeros_like(shift)
            prof2 = prof
        else:
            prof2 = profiles(p_in + shift[..., None] * u)
        black2, white2, good = levels(prof2)
        ok &= good
        f = (prof2 - black2[..., None, None]) / np.maximum(white2 - black2, 1e-9)[..., None, None]
        white_len = (np.sum(f, axis=-1) - 0.5 * (f[..., 0] + f[..., -1])) * (length / (m - 1))
        s_edge = shift + length - white_len
        valid &= np.abs(s_edge - s_cross) <= 0.5 * length
        edge = (p_in + s_edge[..., None] * u).reshape(-1, 2)
        und = self.calib.undistort_px(edge).reshape(T, 4, n, 2)
        n_valid = valid.sum(axis=2)
        ok &= np.all(n_valid >= 3, axis=1)
        lines = _fit_lines(und, valid.astype(np.float64))
        # once more without the points off by more than 3 (robust) standard deviations
        d = np.abs(_line_distances(und, lines))
        d_sorted = np.sort(np.where(valid, d, np.inf), axis=2)
        med = np.take_along_axis(d_sorted, np.maximum((n_valid - 1) // 2, 0)[..., None], axis=2)[..., 0]
        keep = valid & (d <= np.maximum(0.05, 3.0 * 1.4826 * np.where(n_valid > 0, med, 0.0))[..., None])
        refit = keep.sum(axis=2) >= 3
        used = np.where(refit[..., None], keep, valid)
        lines = _fit_lines(und, used.astype(np.float64))
        # a side whose points scatter about their line is not one clean edge (profiles reaching
        # into the neighbouring cells): its corners would be off by more than the fit suggests
        d = _line_distances(und, lines)
        line_rms = np.sqrt(np.sum(np.where(used, d * d, 0.0), axis=2) / np.maximum(used.sum(axis=2), 1))
        cell_px = np.mean(length, axis=2) / (2.0 * self.half_cells)                # (T, 4) across each side
        ok &= np.all(line_rms <= self.max_line_rms_cells * cell_px, axis=1)
        a, b = lines[:, self.prev], lines                                   # corner k: sides k-1, k
        x = np.stack([a[..., 1] * b[..., 2] - a[..., 2] * b[..., 1],
                      a[..., 2] * b[..., 0] - a[..., 0] * b[..., 2],
                      a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]], axis=-1)
        ok &= np.all(np.abs(x[..., 2]) > 1e-12, axis=1)
        pin = x[..., :2] / np.where(np.abs(x[..., 2:3]) > 1e-12, x[..., 2:3], 1.0)
        rays = np.concatenate([pin, np.ones((T, 4, 1))], axis=-1).reshape(-1, 3) @ self.Kinv.T
        out = self.calib.project_px(rays).reshape(T, 4, 2)
        cells_f, min_px, max_px = self.max_shift
        limit = np.clip(cells_f * np.mean(cell_px, axis=1), min_px, max_px)
        ok &= np.all(np.isfinite(out), axis=(1, 2))
        moved = np.nan_to_num(out, nan=1e9, posinf=1e9, neginf=1e9) - c
        ok &= np.max(np.sum(moved * moved, axis=2), axis=1) <= limit**2
        return np.where(ok[:, None, None], out, c), ok


def _line_distances(pts: np.ndarray, lines: np.ndarray) -> np.ndarray:
    """Signed distances (T, 4, n) of points pts (T, 4, n, 2) from their side's line (T, 4, 3)."""
    return np.einsum("tsnk,tsk->tsn", pts, lines[..., :2]) + lines[..., 2:3]


def _fit_lines(pts: np.ndarray, w: np.ndarray) -> np.ndarray:
    """Weighted total-least-squares lines (a, b, c), a x + b y + c = 0 with (a, b) unit, through
    pts (..., n, 2) with weights w (..., n): closed form of the 2 x 2 scatter's minor axis."""
    ws = np.maximum(w.sum(axis=-1, keepdims=True), 1e-12)
    mean = np.sum(pts * w[..., None], axis=-2) / ws                    # (..., 2)
    dx = pts - mean[..., None, :]
    sxx = np.sum(w * dx[..., 0] ** 2, axis=-1)
    syy = np.sum(w * dx[..., 1] ** 2, axis=-1)
    sxy = np.sum(w * dx[..., 0] * dx[..., 1], axis=-1)
    theta = 0.5 * np.arctan2(2.0 * sxy, sxx - syy)                      # direction of the line
    a, b = -np.sin(theta), np.cos(theta)
    return np.stack([a, b, -(a * mean[..., 0] + b * mean[..., 1])], axis=-1)
