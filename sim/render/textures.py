"""The renderer's textures: the procedural ground tile (with clutter), the UGV's top plate with
the bundle on it, their mip pyramids, and a synthetic tag layout for tests and benchmarks.

Texture conventions. A ``PlanarTexture`` is a uint8 image lying in a plane, centred on the
plane frame's origin: texel (col, row) has its centre at x = (col - (w - 1) / 2) * m_per_px,
y = -(row - (h - 1) / 2) * m_per_px (image right = +x, image up = +y), as
``common.bundle.render_bundle_top_view`` draws the bundle in N. The ground tile repeats with
period ``tile_px * m_per_px`` in W: texel (col, row) has its centre at x_W = col * m_per_px,
y_W = -row * m_per_px (modulo the period). Pyramid level L halves the resolution L times;
its texel i sits at level-0 coordinate 2^L i (``cv2.pyrDown`` keeps the centres).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import cv2
import numpy as np

from sim.config import ClutterConfig, GroundConfig, UGVAppearanceConfig

_ARUCO_DICT = cv2.aruco.DICT_APRILTAG_36h11


@dataclass(frozen=True)
class PlanarTexture:
    """A uint8 (h, w) image lying in a plane, centred on its origin (see the module docstring)."""

    image: np.ndarray
    m_per_px: float

    def __post_init__(self):
        img = np.asarray(self.image)
        if img.dtype != np.uint8 or img.ndim != 2 or min(img.shape) < 2:
            raise ValueError(f"texture must be a uint8 (h, w) image, got {img.dtype} {img.shape}")
        if not (math.isfinite(self.m_per_px) and self.m_per_px > 0.0):
            raise ValueError(f"m_per_px must be positive and finite, got {self.m_per_px}")

    @property
    def size_m(self) -> tuple[float, float]:
        h, w = self.image.shape
        return w * self.m_per_px, h * self.m_per_px


# ---------------------------------------------------------------------------- pyramids


def pyramid(image: np.ndarray, min_px: int = 8, wrap: bool = False) -> list[np.ndarray]:
    """Mip levels of an image (level 0 = the image), each ``cv2.pyrDown`` of the previous, until
    the short side would drop below ``min_px``. ``wrap``: the image tiles (power-of-two sides)."""
    levels = [np.ascontiguousarray(image)]
    while min(levels[-1].shape[:2]) // 2 >= min_px:
        src = levels[-1]
        if wrap:
            pad = 4
            big = cv2.copyMakeBorder(src, pad, pad, pad, pad, cv2.BORDER_WRAP)
            down = cv2.pyrDown(big)
            h, w = src.shape[0] // 2, src.shape[1] // 2
            levels.append(np.ascontiguousarray(down[pad // 2 : pad // 2 + h, pad // 2 : pad // 2 + w]))
        else:
            levels.append(cv2.pyrDown(src))
    return levels


# ---------------------------------------------------------------------------- ground


def _wrap_upsample(field: np.ndarray, factor: int) -> np.ndarray:
    """Bicubic upsampling of a periodic field by an integer factor, staying periodic."""
    if factor == 1:
        return field
    pad = 2
    h, w = field.shape
    big = cv2.copyMakeBorder(field, pad, pad, pad, pad, cv2.BORDER_WRAP)
    up = cv2.resize(big, ((w + 2 * pad) * factor, (h + 2 * pad) * factor), interpolation=cv2.INTER_CUBIC)
    o = pad * factor
    return up[o : o + h * factor, o : o + w * factor]


def _wrap_blur(field: np.ndarray, sigma_px: float) -> np.ndarray:
    pad = int(math.ceil(4 * sigma_px)) + 1
    big = cv2.copyMakeBorder(field, pad, pad, pad, pad, cv2.BORDER_WRAP)
    out = cv2.GaussianBlur(big, (0, 0), sigma_px)
    return out[pad:-pad, pad:-pad]


def _fractal(rng: np.random.Generator, n: int, largest_px: float, smallest_px: float, hurst: float) -> np.ndarray:
    """Periodic fractal noise (n, n) float32 of unit std: octaves of white noise at grid spacing
    largest_px .. smallest_px (halving), bicubically upsampled, amplitude ~ spacing^hurst."""
    out = np.zeros((n, n), np.float32)
    spacing = 2 ** int(round(math.log2(max(largest_px, 2.0))))
    while spacing >= max(smallest_px, 1.0) and spacing <= n:
        m = n // spacing
        coarse = rng.standard_normal((m, m)).astype(np.float32)
        out += _wrap_upsample(coarse, spacing) * np.float32(spacing**hurst)
        spacing //= 2
    out -= out.mean()
    return out / max(float(out.std()), 1e-6)


def _draw_wrapped(draw, period_px: int) -> None:
    """Call draw(dx, dy) for the 9 periodic copies so shapes crossing the tile edge wrap."""
    for dy in (-period_px, 0, period_px):
        for dx in (-period_px, 0, period_px):
            draw(dx, dy)


_SHIFT = 4  # cv2 fixed-point bits for sub-pixel drawing
_ONE = 1 << _SHIFT


def _poly(img: np.ndarray, pts: np.ndarray, value: float, period: int) -> None:
    def draw(dx, dy):
        p = np.round((pts + [dx, dy]) * _ONE).astype(np.int32)
        cv2.fillPoly(img, [p], float(value), cv2.LINE_AA, _SHIFT)

    _draw_wrapped(draw, period)


def _rect(c: np.ndarray, half: tuple[float, float], ang: float) -> np.ndarray:
    ca, sa = math.cos(ang), math.sin(ang)
    R = np.array([[ca, -sa], [sa, ca]])
    corners = np.array([[-1, -1], [1, -1], [1, 1], [-1, 1]]) * np.asarray(half)
    return c + corners @ R.T


DECOY_MIN_DISTANCE_BITS = 8  # > the dictionary's correction capacity (5 bits) with a margin


@functools.lru_cache(maxsize=1)
def _codebook() -> np.ndarray:
    """Every Tag36h11 code in its 4 rotations, (587 * 4, 36) bool (white = 1, row-major)."""
    d = cv2.aruco.getPredefinedDictionary(_ARUCO_DICT)
    n = d.bytesList.shape[0]
    codes = []
    for i in range(n):
        bits = cv2.aruco.generateImageMarker(d, i, d.markerSize + 2)[1:-1, 1:-1] > 127
        codes.extend(np.rot90(bits, k).ravel() for k in range(4))
    return np.array(codes)


def _decoy_ok(bits: np.ndarray) -> bool:
    """True when a decoy's 6x6 bits (1 = white) differ from every Tag36h11 code, in every
    rotation, by at least DECOY_MIN_DISTANCE_BITS: no detector setting can correct it into a tag."""
    dist = (_codebook() != np.asarray(bits, bool).ravel()).sum(axis=1)
    return int(dist.min()) >= DECOY_MIN_DISTANCE_BITS


def _clutter(img: np.ndarray, rng: np.random.Generator, cfg: ClutterConfig, m_per_px: float) -> None:
    """Draw the clutter objects into the ground tile (in place)."""
    n = img.shape[0]
    area_m2 = (n * m_per_px) ** 2
    count = int(rng.poisson(cfg.per_100m2 * area_m2 / 100.0))
    lo, hi = cfg.size_m
    for _ in range(count):
        c = rng.uniform(0, n, 2)
        size = rng.uniform(lo, hi) / m_per_px
        ang = rng.uniform(0, math.pi)
        kind = "decoy" if rng.uniform() < cfg.decoy_fraction else rng.choice(["box", "plate", "disc", "marking"])
        if kind == "box":  # cardboard box, top view: light, darker rim, a seam across
            half = (size / 2, size * rng.uniform(0.3, 0.5))
            _poly(img, _rect(c, half, ang), rng.uniform(30, 60), n)
            _poly(img, _rect(c, (half[0] - 2, half[1] - 2), ang), rng.uniform(150, 200), n)
            _poly(img, _rect(c, (half[0] - 2, 0.8), ang), rng.uniform(90, 130), n)
        elif kind == "plate":  # metal plate: dark with a bright frame
            half = (size / 2, size / 2 * rng.uniform(0.6, 1.0))
            _poly(img, _rect(c, half, ang), rng.uniform(170, 220), n)
            _poly(img, _rect(c, (half[0] * 0.85, half[1] * 0.85), ang), rng.uniform(20, 60), n)
        elif kind == "disc":  # manhole / puddle
            t = np.linspace(0, 2 * math.pi, 48, endpoint=False)
            r = size / 2 * (1.0 + 0.05 * rng.standard_normal(t.size).cumsum() / 4)
            pts = c + np.stack([r * np.cos(t), r * np.sin(t) * rng.uniform(0.6, 1.0)], 1)
            _poly(img, pts, rng.uniform(25, 70), n)
        elif kind == "marking":  # paint stripe with square ends
            half = (size * rng.uniform(1.5, 3.0), max(0.05 / m_per_px, size * 0.08))
            _poly(img, _rect(c, half, ang), rng.uniform(200, 240), n)
        else:  # decoy: tag-like square with random bits, never a valid code
            while True:
                bits = (rng.uniform(size=(6, 6)) < 0.5).astype(np.uint8)
                if _decoy_ok(bits):
                    break
            cell = size / 10.0
            _poly(img, _rect(c, (5 * cell, 5 * cell), ang), 235, n)
            _poly(img, _rect(c, (4 * cell, 4 * cell), ang), 20, n)
            ca, sa = math.cos(ang), math.sin(ang)
            for i in range(6):
                for j in range(6):
                    if bits[i, j]:
                        off = np.array([(j - 2.5) * cell, (i - 2.5) * cell])
                        cc = c + np.array([ca * off[0] - sa * off[1], sa * off[0] + ca * off[1]])
                        _poly(img, _rect(cc, (cell / 2, cell / 2), ang), 235, n)


def _seams(img: np.ndarray, rng: np.random.Generator, cfg: GroundConfig) -> None:
    """Dark, thin, wandering cracks / tar seams (in place)."""
    n = img.shape[0]
    count = int(rng.poisson(cfg.seams_per_100m2 * (n * cfg.m_per_px) ** 2 / 100.0))
    for _ in range(count):
        p = rng.uniform(0, n, 2)
        heading = rng.uniform(0, 2 * math.pi)
        steps = int(rng.integers(20, 80))
        seg = 0.05 / cfg.m_per_px
        pts = [p.copy()]
        for _ in range(steps):
            heading += rng.normal(0, 0.25)
            p = p + seg * np.array([math.cos(heading), math.sin(heading)])
            pts.append(p.copy())
        pts = np.array(pts)
        width = max(1, int(round(0.008 / cfg.m_per_px)))
        value = float(rng.uniform(0.4, 0.7)) * cfg.mean_dn

        def draw(dx, dy, pts=pts, width=width, value=value):
            q = np.round((pts + [dx, dy]) * _ONE).astype(np.int32)
            cv2.polylines(img, [q], False, value, width, cv2.LINE_AA, _SHIFT)

        _draw_wrapped(draw, n)


@functools.lru_cache(maxsize=4)
def _ground_tile_cached(ground_json: str, clutter_json: str, seed: int) -> np.ndarray:
    g = GroundConfig.model_validate_json(ground_json)
    c = ClutterConfig.model_validate_json(clutter_json)
    rng = np.random.default_rng([seed, 0x6772])
    n = g.tile_px
    s = g.m_per_px
    structure = _fractal(rng, n, g.structure_scale_m / s, 0.06 / s, hurst=0.8)
    material = _fractal(rng, n, g.material_scale_m / s, 0.1 / s, hurst=0.9)
    # two materials with an irregular, fairly sharp border (~1-2 cm)
    edge = np.tanh(material * 6.0)
    grain = _wrap_blur(rng.standard_normal((n, n)).astype(np.float32), max(g.grain_scale_m / s, 0.5))
    grain /= max(float(grain.std()), 1e-6)
    img = g.mean_dn + g.structure_dn * structure + 0.5 * g.material_dn * edge + g.grain_dn * grain
    tile = np.clip(np.rint(img), 0, 255).astype(np.uint8)
    _seams(tile, rng, g)
    _clutter(tile, rng, c, s)
    tile.setflags(write=False)
    return tile


def ground_tile(ground: GroundConfig, clutter: ClutterConfig, seed: int) -> np.ndarray:
    """The ground tile (tile_px, tile_px) uint8, seamless, deterministic for (config, seed);
    cached (read-only)."""
    return _ground_tile_cached(ground.model_dump_json(), clutter.model_dump_json(), int(seed))


@functools.lru_cache(maxsize=4)
def _ground_pyramid_cached(ground_json: str, clutter_json: str, seed: int, reach_m: float, max_px: int):
    g = GroundConfig.model_validate_json(ground_json)
    period_m = g.tile_px * g.m_per_px
    out = []
    for lv in pyramid(_ground_tile_cached(ground_json, clutter_json, seed), min_px=16, wrap=True):
        n = max(2, min(int(math.ceil(2.0 * reach_m / period_m)) + 1, max_px // lv.shape[0]))
        mosaic = np.tile(lv, (n, n))
        mosaic.setflags(write=False)
        out.append((mosaic, n))
    return tuple(out)


def ground_pyramid(
    ground: GroundConfig, clutter: ClutterConfig, seed: int, reach_m: float = 45.0, max_px: int = 4096
) -> tuple[tuple[np.ndarray, int], ...]:
    """The ground tile's mip levels (level 0 = the tile, seamless at every level), each as a
    mosaic of n x n copies (n >= 2, as many as cover +- reach_m, at most max_px per side): with
    the camera's nadir placed in the middle, a remap stays inside the texture (OpenCV's remap is
    ~5x slower on coordinates it has to wrap). Returns ((mosaic, n), ...); cached."""
    return _ground_pyramid_cached(
        ground.model_dump_json(), clutter.model_dump_json(), int(seed), float(reach_m), int(max_px)
    )


# ---------------------------------------------------------------------------- the UGV


@dataclass(frozen=True)
class UGVTexture:
    """The UGV's top plate with the bundle on it, in N's plane z = 0 centred on N's origin.

    levels: pyramid of (h, w, 2) uint8 [premultiplied value, alpha] (alpha 255 on the UGV,
    0 around it); m_per_px of level 0; centre_px: N's origin in level-0 texel coordinates;
    half_extent_m: (x, y) half sizes of the UGV's footprint (plate or bundle, the larger)."""

    levels: tuple[np.ndarray, ...]
    m_per_px: float
    centre_px: tuple[float, float]
    half_extent_m: tuple[float, float]


def _coverage_1d(n: int, centre: float, half: float) -> np.ndarray:
    """Fraction of each texel [i - 0.5, i + 0.5] inside [centre - half, centre + half]."""
    i = np.arange(n, dtype=np.float64)
    lo = np.maximum(i - 0.5, centre - half)
    hi = np.minimum(i + 0.5, centre + half)
    return np.clip(hi - lo, 0.0, 1.0)


def ugv_texture(bundle: PlanarTexture | None, cfg: UGVAppearanceConfig, m_per_px: float | None = None) -> UGVTexture:
    """Compose the plate (cfg.plate_size_m, cfg.plate_dn) and the bundle print (mapped to
    bundle_black_dn .. bundle_white_dn) at the bundle's resolution (or ``m_per_px`` without a
    bundle), with a transparent margin, and build its pyramid."""
    s = bundle.m_per_px if bundle is not None else (m_per_px or 0.005)
    bh, bw = bundle.image.shape if bundle is not None else (0, 0)
    half_x = max(cfg.plate_size_m[0] / 2, bw * s / 2)
    half_y = max(cfg.plate_size_m[1] / 2, bh * s / 2)
    margin = 64
    # sizes of the same parity as the bundle's, so that its centre lands on the canvas centre
    w = int(math.ceil(2 * half_x / s)) + 2 * margin
    h = int(math.ceil(2 * half_y / s)) + 2 * margin
    w += (w - bw) % 2
    h += (h - bh) % 2
    cx, cy = (w - 1) / 2.0, (h - 1) / 2.0
    cov = np.outer(_coverage_1d(h, cy, cfg.plate_size_m[1] / 2 / s), _coverage_1d(w, cx, cfg.plate_size_m[0] / 2 / s))
    value = cov * cfg.plate_dn
    alpha = cov.copy()
    if bundle is not None:
        x0, y0 = (w - bw) // 2, (h - bh) // 2
        lut = cfg.bundle_black_dn + (cfg.bundle_white_dn - cfg.bundle_black_dn) * np.arange(256) / 255.0
        value[y0 : y0 + bh, x0 : x0 + bw] = lut[bundle.image]
        alpha[y0 : y0 + bh, x0 : x0 + bw] = 1.0
    tex = np.dstack([np.rint(value * alpha), np.rint(alpha * 255.0)]).clip(0, 255).astype(np.uint8)
    return UGVTexture(tuple(pyramid(tex, min_px=8)), s, (cx, cy), (half_x, half_y))


# ---------------------------------------------------------------------------- test layout


def synthetic_bundle(
    m_per_px: float = 0.002,
    big_side_m: float = 0.5,
    small_side_m: float = 0.08,
    big_id: int = 0,
    small_ids: tuple[int, ...] = (1, 2, 3, 4),
) -> tuple[PlanarTexture, dict[int, np.ndarray]]:
    """A bundle-like print for tests and benchmarks (not the project's bundle): a big Tag36h11
    at the centre and four small ones beside its corners, white around.

    Returns the texture and each tag's corners in N (id -> (4, 3) m, TL TR BR BL as seen from
    above with x_N right and y_N up, z = 0)."""
    d = cv2.aruco.getPredefinedDictionary(_ARUCO_DICT)
    gap = 0.07
    # white margins: with less, OpenCV's detector loses the big tag once the sheet lies on a
    # dark plate (its candidate merges with the sheet's outline)
    half_w = big_side_m / 2 + gap + small_side_m + 0.05
    half_h = big_side_m / 2 + 0.08
    w = int(round(2 * half_w / m_per_px))
    h = int(round(2 * half_h / m_per_px))
    img = np.full((h, w), 255, np.uint8)
    corners: dict[int, np.ndarray] = {}

    def place(tag_id: int, cx_m: float, cy_m: float, side_m: float) -> None:
        side_px = int(round(side_m / m_per_px))
        marker = cv2.aruco.generateImageMarker(d, tag_id, side_px)
        col0 = int(round((w - 1) / 2 + cx_m / m_per_px - (side_px - 1) / 2))
        row0 = int(round((h - 1) / 2 - cy_m / m_per_px - (side_px - 1) / 2))
        img[row0 : row0 + side_px, col0 : col0 + side_px] = marker
        # texel edges -> metres: left edge col0 - 0.5, top edge row0 - 0.5
        xl = (col0 - 0.5 - (w - 1) / 2) * m_per_px
        xr = xl + side_px * m_per_px
        yt = -(row0 - 0.5 - (h - 1) / 2) * m_per_px
        yb = yt - side_px * m_per_px
        corners[tag_id] = np.array([[xl, yt, 0], [xr, yt, 0], [xr, yb, 0], [xl, yb, 0]], dtype=float)

    place(big_id, 0.0, 0.0, big_side_m)
    ox = big_side_m / 2 + gap + small_side_m / 2
    oy = big_side_m / 2 - small_side_m / 2
    for tag_id, (sx, sy) in zip(small_ids, [(1, 1), (-1, 1), (-1, -1), (1, -1)]):
        place(tag_id, sx * ox, sy * oy, small_side_m)
    return PlanarTexture(img, m_per_px), corners
