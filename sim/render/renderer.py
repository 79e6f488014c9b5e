"""The simulated camera: a calibrated, distorted, noisy, motion-blurred image of the ground, the
clutter on it, the UGV with its bundle, and the sky.

Geometry. Every output pixel's undistorted ray [x, y, 1] (in C) is fixed by the calibration and
computed once (``lens.pixel_rays``). Per frame, the rays meet the ground plane z = 0 of W, on
which both the ground and the UGV (N's plane z = 0) lie; the plane point maps to texel
coordinates by a homography, and ``cv2.remap`` samples the texture there, so the lens distortion
costs nothing per frame. The UGV's map is exact per pixel and computed only inside its bounding
box; the ground's (and the haze and sky) come from a coarse grid (``map_step_px``) upsampled
bilinearly (exact for the affine part; well under 0.1 px off for the perspective part at the
ranges flown). Textures are filtered by picking a mip level per frame from the footprint of a
pixel on them (the ground's at its near part, the UGV's at the UGV); the distant ground fades
to its mean where even that level would alias, then to the haze.

Photometry, in order: the ground layer (at 1/``ground_downsample`` resolution), motion-blurred
along the ground's streak, hazed and with the sky, brought to full resolution; the UGV composited
over it at full resolution (premultiplied alpha), blurred along its own streak (its motion
relative to the camera); pixels outside the lens's valid field black; Gaussian PSF; gain
(exposure process, clipping at 255); shot + read noise; 8-bit rounding and clipping. Streak = the
image motion of a reference point during the exposure (the ground point on the optical axis,
N's origin), from the camera's and the UGV's velocities.
"""

from __future__ import annotations

import functools
import math
import time
from dataclasses import dataclass, field

import cv2
import numpy as np

from common.mathutil import clamp, cross3
from sim.config import RenderConfig
from sim.render.blur import line_blur
from sim.render.lens import check_calibration, coarse_rays, distort, pixel_rays
from sim.render.radiometry import ExposureProcess, SensorNoise
from sim.render.textures import PlanarTexture, ground_pyramid, ugv_texture
from sim.render.world import RenderWorld

_STATS_STEP_PX = 8  # grid of the haze / level statistics when the ground map is per pixel
_MIN_HEIGHT_M = 1e-3  # a camera at or below the ground sees it from this height
_FAR_ALIAS_RATIO = (2.0, 6.0)  # footprint / texel: start and end of a fade (near -> far level -> mean)
_FAR_LEVELS = 4  # the far ground's level is this many octaves coarser
_GROUND_REACH_M = 45.0  # the ground mosaics cover at least this far from the nadir (beyond: the mean)


@functools.lru_cache(maxsize=8)
def _rays_cached(K_bytes: bytes, d_bytes: bytes, size: tuple[int, int], scale: int = 1):
    K = np.frombuffer(K_bytes).reshape(3, 3)
    d = np.frombuffer(d_bytes)
    rays, ok = pixel_rays(K, d, size, scale)
    rays.setflags(write=False)
    ok.setflags(write=False)
    return rays, ok


@functools.lru_cache(maxsize=8)
def _coarse_cached(K_bytes: bytes, d_bytes: bytes, size: tuple[int, int], step: int):
    """The coarse grid's rays m = [x, y, 1] (hc + 2, wc + 2, 3) and the square root of each
    sample's pixel solid angle (sr): |det d(x, y)/d(u, v)| / |m|^3."""
    K = np.frombuffer(K_bytes).reshape(3, 3)
    d = np.frombuffer(d_bytes)
    xy = coarse_rays(K, d, size, step)
    m = np.dstack([xy, np.ones(xy.shape[:2])])
    _, _, (a, b, c, e) = distort(xy[..., 0], xy[..., 1], d)
    det = np.abs(a * e - b * c) * K[0, 0] * K[1, 1]
    omega = 1.0 / (np.maximum(det, 1e-12) * np.linalg.norm(m, axis=2) ** 3)
    sqrt_omega = np.sqrt(omega)
    m.setflags(write=False)
    sqrt_omega.setflags(write=False)
    return m, sqrt_omega


@dataclass
class RenderInfo:
    """What the last frame was made of (for tests and telemetry). Streaks in px (dx, dy);
    ugv_rect (x0, y0, x1, y1) px of the UGV's box or None; levels are mip levels;
    haze_fraction: share of coarse samples with haze or sky; stage_ms: wall time per stage."""

    t_s: float = math.nan
    gain: float = math.nan
    ground_level: int = 0
    ugv_level: int = 0
    ugv_rect: tuple[int, int, int, int] | None = None
    ground_streak_px: tuple[float, float] = (0.0, 0.0)
    ugv_streak_px: tuple[float, float] = (0.0, 0.0)
    haze_fraction: float = 0.0
    stage_ms: dict[str, float] = field(default_factory=dict)


def plane_homography(R_W_C: np.ndarray, p_C_in_W: np.ndarray) -> np.ndarray:
    """3x3 H with [P_x, P_y, 1] ~ H [x, y, 1]: the point of W's plane z = 0 on the ray of the
    undistorted normalised image point (x, y) (for rays that point down)."""
    r1, r2, r3 = R_W_C
    cx, cy, cz = p_C_in_W
    return np.array([cx * r3 - cz * r1, cy * r3 - cz * r2, r3])


@dataclass(frozen=True)
class _Grid:
    """A pixel grid (size (w, h)) and the coarse grid over it (``step`` px): coarse sample (i, j)
    sits at pixel ((j - 1) step + (step - 1) / 2, (i - 1) step + (step - 1) / 2)."""

    step: int
    size: tuple[int, int]

    def pixel(self, idx):
        return (idx - 1) * self.step + (self.step - 1) / 2.0

    def rect_of(self, mask: np.ndarray, margin_px: int = 0) -> tuple[int, int, int, int] | None:
        """Pixel rect (x0, y0, x1, y1) covering the coarse cells around mask's True samples,
        grown by margin_px, clipped to the grid; None if empty."""
        w, h = self.size
        ii = np.nonzero(mask.any(axis=1))[0]
        if ii.size == 0:
            return None
        jj = np.nonzero(mask.any(axis=0))[0]
        s = self.step
        x0 = max(0, int(math.floor(self.pixel(jj[0]))) - s - margin_px)
        x1 = min(w, int(math.ceil(self.pixel(jj[-1]))) + s + margin_px + 1)
        y0 = max(0, int(math.floor(self.pixel(ii[0]))) - s - margin_px)
        y1 = min(h, int(math.ceil(self.pixel(ii[-1]))) + s + margin_px + 1)
        if x1 <= x0 or y1 <= y0:
            return None
        return x0, y0, x1, y1

    def upsample(self, F: np.ndarray, rect: tuple[int, int, int, int] | None = None) -> np.ndarray:
        """The coarse field F (float32, 1 or 2 channels) bilinearly at every pixel of rect (all
        of the grid when None): what resizing all of F by the step gives, at the block's cost."""
        w, h = self.size
        x0, y0, x1, y1 = rect or (0, 0, w, h)
        s = self.step
        half = (s - 1) / 2.0
        i_lo = max(0, int(math.floor((y0 - half) / s + 1)) - 1)
        i_hi = min(F.shape[0] - 1, int(math.ceil((y1 - 1 - half) / s + 1)) + 1)
        j_lo = max(0, int(math.floor((x0 - half) / s + 1)) - 1)
        j_hi = min(F.shape[1] - 1, int(math.ceil((x1 - 1 - half) / s + 1)) + 1)
        block = F[i_lo : i_hi + 1, j_lo : j_hi + 1]
        if not block.flags.c_contiguous:
            block = np.ascontiguousarray(block)
        up = cv2.resize(block, ((j_hi - j_lo + 1) * s, (i_hi - i_lo + 1) * s), interpolation=cv2.INTER_LINEAR)
        oy, ox = (i_lo - 1) * s, (j_lo - 1) * s
        return up[y0 - oy : y1 - oy, x0 - ox : x1 - ox]


class CameraRenderer:
    """Renders ``RenderWorld`` captures with a calibrated camera.

    K (3, 3) and dist (4, 5 or 8 OpenCV coefficients, or None) of a (width, height) image;
    cfg: ``RenderConfig``; rng: noise and exposure changes (the scene comes from
    ``cfg.scene_seed``); bundle: the bundle's print as a ``PlanarTexture`` in N (None: the
    plate alone). ``render(world)`` returns a new (H, W) uint8 (mono8) or (H, W, 3) (bgr8).
    """

    def __init__(
        self,
        K: np.ndarray,
        dist: np.ndarray | None,
        size: tuple[int, int],
        cfg: RenderConfig,
        rng: np.random.Generator,
        bundle: PlanarTexture | None = None,
    ):
        K, d, (w, h) = check_calibration(K, dist, size)
        self.K, self.dist, self.size = K, d, (w, h)
        self.cfg = cfg
        self.rng = rng
        kb, db = K.tobytes(), d.tobytes()
        self._rays, valid = _rays_cached(kb, db, (w, h))
        self._keep = None if valid.all() else np.ascontiguousarray(np.where(valid, 255, 0).astype(np.uint8))
        self._exact_ground = cfg.map_step_px == 1
        step = _STATS_STEP_PX if self._exact_ground else cfg.map_step_px
        ds = cfg.ground_downsample
        self._ds = ds
        self._full = _Grid(step, (w, h))
        self._layer = _Grid(step // ds, (math.ceil(w / ds), math.ceil(h / ds)))
        if self._exact_ground:
            self._layer_rays = self._rays if ds == 1 else _rays_cached(kb, db, (w, h), ds)[0]
        m, self._sqrt_omega = _coarse_cached(kb, db, (w, h), step)
        self._mx, self._my = np.ascontiguousarray(m[..., 0]), np.ascontiguousarray(m[..., 1])
        self._inv_norm = 1.0 / np.linalg.norm(m, axis=2)
        self._inner = np.zeros(m.shape[:2], bool)
        self._inner[1:-1, 1:-1] = True
        self._ground = ground_pyramid(cfg.ground, cfg.clutter, cfg.scene_seed, reach_m=_GROUND_REACH_M)
        self._ground_mean = float(self._ground[-1][0].mean())
        self._ugv = ugv_texture(bundle, cfg.ugv)
        self._f_px = math.sqrt(K[0, 0] * K[1, 1])
        self._exposure = ExposureProcess(cfg.exposure, rng)
        self._noise = SensorNoise(cfg.noise, (h, w), rng)
        self._frame = np.empty((h, w), np.uint8)
        lw, lh = self._layer.size
        self._ground_img = self._frame if ds == 1 else np.empty((lh, lw), np.uint8)
        self.last_info = RenderInfo()

    # ------------------------------------------------------------------ helpers

    def _streak(self, P: np.ndarray, v_P: np.ndarray, world: RenderWorld, R_C_W: np.ndarray, T: float):
        """Image motion (dx, dy) px during the exposure T of a point P (W) moving at v_P (W)."""
        if T <= 0.0:
            return 0.0, 0.0
        p = R_C_W @ (P - world.p_C_in_W)
        pdot = R_C_W @ (v_P - world.v_C_in_W) - cross3(world.omega_C_in_C, p)
        a, b = p - 0.5 * T * pdot, p + 0.5 * T * pdot
        if min(a[2], b[2]) < 0.05 * max(p[2], 1e-3) or p[2] <= 0.0:
            return 0.0, 0.0
        uv, _ = cv2.projectPoints(np.stack([a, b]), np.zeros(3), np.zeros(3), self.K, self.dist)
        dx, dy = (uv[1, 0] - uv[0, 0]).tolist()
        L = math.hypot(dx, dy)
        cap = self.cfg.blur.max_length_px
        if not math.isfinite(L):
            return 0.0, 0.0
        if L > cap:
            dx, dy = dx * cap / L, dy * cap / L
        return dx, dy

    def _blur(self, img: np.ndarray, streak: tuple[float, float], scale: float = 1.0) -> np.ndarray:
        """Line blur along streak (full-resolution px) of an image at 1/scale resolution."""
        b = self.cfg.blur
        if not b.enabled or math.hypot(*streak) < max(b.min_length_px, 1e-6):
            return img
        return line_blur(img, streak[0] / scale, streak[1] / scale)

    def _haze_weights(self, u: np.ndarray, c_z: float, Lf: int) -> tuple[np.ndarray, np.ndarray]:
        """(1 - A, CA) of the ground at inverse distance u (1/m; u <= 0: sky / infinitely far):
        the haze over distance, and the far level's fade to the mean where a pixel's footprint
        (flat ground: 1 / (u f sqrt(c_z u)), f the mean focal length in layer px) spans many of its
        texels."""
        sky_cfg = self.cfg.sky
        pos = u > 0.0
        up = np.where(pos, u, 1.0)
        dist = np.where(pos, 1.0 / up, np.inf)
        w_fog = 1.0 - np.exp(-np.maximum(dist - sky_cfg.haze_start_m, 0.0) / sky_cfg.haze_visibility_m)
        fp = np.where(pos, self._ds / (up * self._f_px * np.sqrt(c_z * up)), np.inf)  # per layer px
        r0, r1 = _FAR_ALIAS_RATIO
        w_mean = np.clip((fp / (self.cfg.ground.m_per_px * 2**Lf) - r0) / (r1 - r0), 0.0, 1.0)
        keep = (1.0 - w_fog) * (1.0 - w_mean)
        CA = w_fog * sky_cfg.horizon_dn + (1.0 - w_fog) * w_mean * self._ground_mean
        return keep, CA

    # ------------------------------------------------------------------ render

    def render(self, world: RenderWorld) -> np.ndarray:
        cfg = self.cfg
        R_W_C = world.R_W_C
        R_C_W = R_W_C.T
        c = world.p_C_in_W.copy()
        c[2] = max(c[2], _MIN_HEIGHT_M)
        T = cfg.exposure.exposure_time_s if world.exposure_s is None else world.exposure_s
        info = RenderInfo(t_s=world.t_s)
        clock = [time.perf_counter()]

        def lap(name: str) -> None:
            now = time.perf_counter()
            info.stage_ms[name] = (now - clock[0]) * 1e3
            clock[0] = now

        sky_cfg = cfg.sky
        g_levels = self._ground
        sg = cfg.ground.m_per_px
        layer = self._layer

        # ---- coarse grid: rays d = R_W_C m (|d| = |m|), ground points, footprints
        r1_, r2_, r3_ = R_W_C
        mx, my = self._mx, self._my
        dz = r3_[0] * mx + r3_[1] * my + r3_[2]
        sin_e = dz * self._inv_norm
        u = sin_e * (-1.0 / c[2])  # 1 / distance to the ground along the ray; <= 0: sky
        d_max = sky_cfg.haze_start_m + 10.0 * sky_cfg.haze_visibility_m
        near = u > 1.0 / d_max
        # P = c + t d with t = c_z / -d_z on the ground, t = d_max / |d| (clamped) beyond
        t = np.where(near, -c[2] / np.where(near, dz, -1.0), d_max * self._inv_norm)
        Px = c[0] + t * (r1_[0] * mx + r1_[1] * my + r1_[2])
        Py = c[1] + t * (r2_[0] * mx + r2_[1] * my + r2_[2])
        # m per px: sqrt of the pixel's area on the ground, distance^2 * solid angle / cos(incidence)
        u_safe = np.where(near, u, 1.0)
        fp = np.where(near, self._sqrt_omega / (u_safe * np.sqrt(u_safe * c[2])), np.inf)

        # ground level from the near ground's footprint (at the layer's resolution)
        sel = near & self._inner & (u > 1.0 / max(sky_cfg.haze_start_m, 1.0))
        if not sel.any():
            sel = near & self._inner
        if sel.any():
            v = fp[sel]
            k30 = int(0.3 * (v.size - 1))
            fp_g = float(np.partition(v, k30)[k30]) * self._ds  # 30th percentile
        else:
            fp_g = sg * 2 ** (len(g_levels) - 1)
        Lg = clamp(round(math.log2(max(fp_g / sg, 1e-6)) + cfg.optics.mip_bias), 0, len(g_levels) - 1)
        Lf = min(Lg + _FAR_LEVELS, len(g_levels) - 1)
        info.ground_level = Lg
        r0, r1 = _FAR_ALIAS_RATIO
        if Lf > Lg:  # near level -> far level where the near one would alias
            w_far = np.where(near, np.clip((fp * self._ds / (sg * 2**Lg) - r0) / (r1 - r0), 0.0, 1.0), 1.0)
        else:
            w_far = np.zeros_like(fp)
        keep_c, _ = self._haze_weights(u, c[2], Lf)
        hazy = keep_c < 1.0 - 0.5 / 255.0
        gone = _erode(keep_c <= 0.5 / 255.0)  # and so are its neighbours: the map may skip it
        info.haze_fraction = float(hazy[self._inner].mean())
        lap("coarse")

        # ---- ground layer: near level everywhere, the far level blended in where the near one aliases
        gimg = self._ground_img
        tile0 = cfg.ground.tile_px
        nadir0 = (c[0] / sg, -c[1] / sg)  # level-0 texel coordinates of the nadir (unwrapped)

        def offset(L: int) -> tuple[float, float]:
            """Level-0 texel offset (multiple of the tile) placing the nadir mid-mosaic at level L."""
            lo = (g_levels[L][1] / 2.0 - 0.5) * tile0
            return tuple(math.floor((v - lo) / tile0) * tile0 for v in nadir0)

        def coords(L: int, skip: np.ndarray) -> np.ndarray:
            oc, orr = offset(L)
            X = np.where(skip, nadir0[0], Px / sg) - oc
            Y = np.where(skip, nadir0[1], -Py / sg) - orr
            return (np.dstack([X, Y]) * 2.0**-L).astype(np.float32)

        border = dict(borderMode=cv2.BORDER_CONSTANT, borderValue=self._ground_mean)
        if self._exact_ground:
            oc, orr = offset(Lg)
            H = np.diag([2.0**-Lg, 2.0**-Lg, 1.0]) @ np.array(
                [[1 / sg, 0, -oc], [0, -1 / sg, -orr], [0, 0, 1]]
            ) @ plane_homography(R_W_C, c)
            gmap = cv2.perspectiveTransform(self._layer_rays, H)
            gmap = np.clip(np.nan_to_num(gmap, nan=-1.0, posinf=-1.0, neginf=-1.0), -1e6, 1e6, out=gmap)
        else:
            gmap = layer.upsample(coords(Lg, gone | _erode(w_far >= 1.0)))
        cv2.remap(g_levels[Lg][0], gmap, None, cv2.INTER_LINEAR, dst=gimg, **border)
        rect = layer.rect_of((w_far > 0.0) & ~gone) if Lf > Lg else None
        if rect is not None:
            x0, y0, x1, y1 = rect
            fmap = layer.upsample(coords(Lf, gone), rect)
            far_img = cv2.remap(g_levels[Lf][0], fmap, None, cv2.INTER_LINEAR, **border)
            wf = layer.upsample(w_far.astype(np.float32), rect)
            sub = gimg[y0:y1, x0:x1]
            np.copyto(sub, cv2.blendLinear(sub, far_img, 1.0 - wf, wf))
        lap("ground")

        # ground blur: the ground point on the optical axis (or far along it)
        axis = R_W_C[:, 2]
        t_axis = c[2] / -axis[2] if axis[2] < -1e-6 else math.inf
        P_ref = c + min(t_axis, sky_cfg.haze_start_m) * axis
        gs = self._streak(P_ref, np.zeros(3), world, R_C_W, T)
        info.ground_streak_px = gs
        blurred = self._blur(gimg, gs, self._ds)
        if blurred is not gimg:
            np.copyto(gimg, blurred)
        lap("ground_blur")

        # ---- haze and sky, per pixel from the interpolated inverse distance
        if hazy.any():
            g_e = math.sin(math.radians(sky_cfg.gradient_elevation_deg))
            sky_d = (sky_cfg.zenith_dn - sky_cfg.horizon_dn) * (1.0 - np.exp(-np.maximum(sin_e, 0.0) / g_e))
            self._composite_haze(gimg, u, sky_d, hazy, c[2], Lf)
        frame = self._frame
        if self._ds > 1:
            cv2.resize(gimg, self.size, dst=frame, interpolation=cv2.INTER_LINEAR)
        lap("haze")

        # ---- UGV, at full resolution
        cy_, sy_ = math.cos(world.yaw_N_rad), math.sin(world.yaw_N_rad)
        pN = world.p_N_in_W
        ex, ey = Px - pN[0], Py - pN[1]
        xN = cy_ * ex + sy_ * ey
        yN = -sy_ * ex + cy_ * ey
        hx, hy = self._ugv.half_extent_m
        inside = near & (np.abs(xN) <= hx) & (np.abs(yN) <= hy)
        if inside.any():
            us = self._streak(np.array([pN[0], pN[1], 0.0]), world.v_N_in_W, world, R_C_W, T)
            info.ugv_streak_px = us
            self._draw_ugv(world, c, inside, fp, us, info)
        lap("ugv")

        if self._keep is not None:
            cv2.bitwise_and(frame, self._keep, dst=frame)
        if cfg.optics.psf_sigma_px > 0.0:
            k = 2 * math.ceil(2.0 * cfg.optics.psf_sigma_px) + 1  # +-2 sigma: 95 % of the mass, renormalised
            cv2.GaussianBlur(frame, (k, k), cfg.optics.psf_sigma_px, dst=frame)

        # ---- exposure, noise, quantisation
        gain = self._exposure.gain_at(world.t_s)
        info.gain = gain
        out = self._noise.apply(frame, gain)
        lap("sensor")
        self.last_info = info
        if cfg.encoding == "bgr8":
            return cv2.cvtColor(out, cv2.COLOR_GRAY2BGR)
        return out

    def _draw_ugv(self, world, c, inside, fp, streak, info) -> None:
        ugv = self._ugv
        rect = self._full.rect_of(inside, margin_px=int(math.ceil(math.hypot(*streak) / 2)) + 2)
        if rect is None:
            return
        x0, y0, x1, y1 = rect
        info.ugv_rect = rect
        optics = self.cfg.optics
        fp_u = float(np.median(fp[inside]))
        ss = optics.ugv_supersample if fp_u >= optics.ugv_supersample_min_footprint_m else 1
        fp_u /= ss
        Lu = round(math.log2(max(fp_u / ugv.m_per_px, 1e-6)) + self.cfg.optics.mip_bias)
        Lu = clamp(Lu, 0, len(ugv.levels) - 1)
        info.ugv_level = Lu
        cy_, sy_ = math.cos(world.yaw_N_rad), math.sin(world.yaw_N_rad)
        px, py = world.p_N_in_W[0], world.p_N_in_W[1]
        A_NW = np.array([[cy_, sy_, -(cy_ * px + sy_ * py)], [-sy_, cy_, sy_ * px - cy_ * py], [0.0, 0.0, 1.0]])
        cx0, cy0 = ugv.centre_px
        T0 = np.array([[1 / ugv.m_per_px, 0.0, cx0], [0.0, -1 / ugv.m_per_px, cy0], [0.0, 0.0, 1.0]])
        S = np.diag([1 / 2**Lu, 1 / 2**Lu, 1.0])
        H = S @ T0 @ A_NW @ plane_homography(world.R_W_C, c)
        rays = self._rays[y0:y1, x0:x1]
        if ss > 1:  # sub-pixel centres: the rays are smooth, so interpolating them is exact to << 0.01 px
            rays = cv2.resize(rays, (ss * (x1 - x0), ss * (y1 - y0)), interpolation=cv2.INTER_LINEAR)
        umap = cv2.perspectiveTransform(rays, H)
        tex = cv2.remap(
            ugv.levels[Lu], umap, None, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=(0, 0)
        )
        tex = self._blur(tex, streak, scale=1.0 / ss)
        if ss > 1:
            tex = cv2.resize(tex, (x1 - x0, y1 - y0), interpolation=cv2.INTER_AREA)
        value, alpha = cv2.split(tex)
        sub = self._frame[y0:y1, x0:x1]
        cv2.multiply(sub, cv2.bitwise_not(alpha), dst=sub, scale=1.0 / 255.0)
        cv2.add(sub, value, dst=sub)

    def _composite_haze(self, img, u: np.ndarray, sky_d: np.ndarray, hazy: np.ndarray, c_z: float, Lf: int) -> None:
        """img = img (1 - A) + CA + sky_d on the hazy pixels of the ground layer: (1 - A, CA)
        looked up per pixel from its inverse distance u (interpolated: smooth across the horizon,
        unlike A), sky_d the sky's brightness above horizon_dn (0 below the horizon)."""
        layer = self._layer
        rect = layer.rect_of(hazy)
        if rect is None:
            return
        x0, y0, x1, y1 = rect
        # LUT over u in [0, u_max]: u_max beyond where the haze and the fade start
        r0 = _FAR_ALIAS_RATIO[0]
        f_sq = self._f_px / self._ds * math.sqrt(c_z) * self.cfg.ground.m_per_px * 2**Lf * r0
        u_max = max(1.0 / max(self.cfg.sky.haze_start_m, 1e-3), f_sq ** (-2.0 / 3.0)) * 1.05
        keep_lut, ca_lut = self._haze_weights(np.linspace(0.0, u_max, 256), c_z, Lf)
        keep_lut[0], ca_lut[0] = 0.0, self.cfg.sky.horizon_dn  # u = 0: the horizon
        uu, sd = cv2.split(layer.upsample(np.dstack([u, sky_d]).astype(np.float32), rect))
        idx = cv2.convertScaleAbs(cv2.max(uu, 0.0), alpha=255.0 / u_max)
        keep = cv2.LUT(idx, keep_lut.astype(np.float32).reshape(1, 256))
        ca = cv2.LUT(idx, ca_lut.astype(np.float32).reshape(1, 256))
        sub = img[y0:y1, x0:x1]
        f = cv2.multiply(sub, keep, dtype=cv2.CV_32F)
        cv2.add(f, ca, dst=f)
        cv2.add(f, sd, dst=f)
        np.copyto(sub, cv2.convertScaleAbs(f))


def _erode(mask: np.ndarray) -> np.ndarray:
    """True where mask and its 8 neighbours are all True (the grid's edges count as True)."""
    m = mask.copy()
    m[1:, :] &= mask[:-1, :]
    m[:-1, :] &= mask[1:, :]
    n = m.copy()
    m[:, 1:] &= n[:, :-1]
    m[:, :-1] &= n[:, 1:]
    return m
