"""The AprilTag bundle on the UGV: its layout, the tag corners in N, and its printable top view.

Shared by the UAV's detector (``uav_agent.perception``) and the simulator's camera renderer.

Frames and conventions
----------------------
N is the UGV frame (x forward, y left, z up). The bundle lies in N's plane z = 0. Each tag has a
centre (x, y) in N (m), a yaw about N's z (deg at the config edge) and a side length: the outer
edge of its black border (the 8-cell square of a Tag36h11 as OpenCV's aruco draws it: a one-cell
black border around 6 x 6 data cells). Every tag needs a white quiet zone one cell wide around
that border; the top view paints it.

A tag is drawn upright in its own frame T (x_T right, y_T up) as ``cv2.aruco.generateImageMarker``
draws it (image row 0 at +y_T). ``tag_corners_in_N`` gives its corners in the order the detector
reports them, TL TR BR BL of that upright image: T-coordinates (-s/2, +s/2), (+s/2, +s/2),
(+s/2, -s/2), (-s/2, -s/2), then rotated by the yaw and shifted to the centre. A camera looking
down at the bundle from +z with N's +x to the image right (so N's +y is image up: R_C_N =
diag(1, -1, -1)) sees a yaw-0 tag upright and reports exactly these corners in this order
(tests/perception/test_bundle.py checks it with the real detector).

Nesting: a tag may sit inside another tag's central quiet region -- the square of 2 x 2 cells at
the centre of the outer tag's data (side = outer side / 4). The nested tag together with its own
one-cell quiet zone must fit inside that square: side_inner * 10 / 8 <= side_outer / 4, i.e.
side_inner <= side_outer / 5 (equality: the inner tag plus quiet zone replaces the outer tag's
central 2 x 2 data cells exactly). Any other overlap of two tags (quiet zones included) is an
error. ``configs/bundle.yaml`` explains the default nested bundle and its ids.

Top view (``render_bundle_top_view``)
-------------------------------------
A uint8 mono image, white (255) outside the tags; image centre = N's origin, image right = +x_N,
image up = +y_N, ``px_per_m`` pixels per metre. Its size is even in both directions, H x W =
``top_view_shape(bundle, px_per_m, margin_m)``: W = 2 * ceil(x_max * px_per_m), H likewise, where
x_max / y_max are the bundle's largest |x| / |y| including the quiet zones, plus ``margin_m``. So
N's origin is the corner shared by the four central pixels, and

    pixel column i covers x in [(i - W/2) / K, (i + 1 - W/2) / K]  (K = px_per_m; centre at +0.5)
    pixel row j covers    y in [(H/2 - j - 1) / K, (H/2 - j) / K]

and the whole image covers x in [-W/(2K), W/(2K)], y in [-H/(2K), H/(2K)] exactly (pixel edges).
``top_view_px_from_N`` is the 3 x 3 homography from (x, y, 1) in N to OpenCV pixel coordinates
(pixel centres at integers, as ``cv2.warpPerspective`` and ``cv2.remap`` use them):
u = x K + W/2 - 1/2, v = -y K + H/2 - 1/2. Each pixel is black or white by the cell under its centre
(no anti-aliasing; printers and texture samplers filter themselves).
"""

from __future__ import annotations

import math
from functools import lru_cache
from pathlib import Path
from typing import Literal

import numpy as np
from pydantic import Field, ValidationError, field_validator, model_validator

from common.config import ConfigError, StrictModel, load_yaml, resolve_config_path

CELLS = 8
"""Cells across a Tag36h11 including its black border (6 data cells + 2 border cells)."""
DATA_CELLS = 6
QUIET_CELLS = 1
"""White cells a tag needs around its black border (AprilTag's minimum)."""

FAMILIES = {"tag36h11": ("DICT_APRILTAG_36h11", 587)}
"""Supported families: name -> (OpenCV aruco dictionary, number of ids)."""

DEFAULT_BUNDLE = "bundle.yaml"
_EPS_M = 1e-9


class BundleError(ConfigError):
    """A bundle file or layout is invalid (one line naming the file and the field)."""


class TagConfig(StrictModel):
    """One tag: id, side (m, outer edge of the black border), centre (m) and yaw (deg) in N's plane."""

    id: int = Field(ge=0, description="tag id in the family")
    side_m: float = Field(gt=0.0, le=100.0, allow_inf_nan=False, description="black-border outer edge, m")
    center_in_N_m: tuple[float, float] = Field((0.0, 0.0), description="tag centre (x, y) in N, m")
    yaw_deg: float = Field(0.0, ge=-360.0, le=360.0, allow_inf_nan=False,
                           description="rotation of the tag about N's z, deg (0: upright in the top view)")

    @field_validator("center_in_N_m")
    @classmethod
    def _finite_centre(cls, v: tuple[float, float]) -> tuple[float, float]:
        if not all(math.isfinite(c) and abs(c) <= 100.0 for c in v):
            raise ValueError(f"centre must be finite and within 100 m, got {v}")
        return v

    @property
    def cell_m(self) -> float:
        return self.side_m / CELLS

    @property
    def yaw(self) -> float:
        return math.radians(self.yaw_deg)


class BundleConfig(StrictModel):
    """The bundle: a tag family and its tags (``configs/bundle.yaml``)."""

    family: Literal["tag36h11"] = "tag36h11"
    tags: list[TagConfig] = Field(min_length=1)

    @model_validator(mode="after")
    def _check_layout(self) -> "BundleConfig":
        n_ids = FAMILIES[self.family][1]
        seen: set[int] = set()
        for t in self.tags:
            if t.id >= n_ids:
                raise ValueError(f"tag id {t.id} not in {self.family} (ids 0..{n_ids - 1})")
            if t.id in seen:
                raise ValueError(f"duplicate tag id {t.id}")
            seen.add(t.id)
        for i, a in enumerate(self.tags):
            for b in self.tags[i + 1:]:
                relation = tag_relation(a, b)
                if relation == "overlap":
                    raise ValueError(
                        f"tags {a.id} and {b.id} overlap (a tag needs a white quiet zone one cell wide "
                        "and may sit only inside another tag's central 2x2-cell region)")
        return self

    def tag(self, tag_id: int) -> TagConfig:
        for t in self.tags:
            if t.id == tag_id:
                return t
        raise KeyError(tag_id)

    @property
    def ids(self) -> tuple[int, ...]:
        return tuple(t.id for t in self.tags)

    @property
    def aruco_dictionary(self) -> str:
        """Name of the OpenCV aruco dictionary constant (``cv2.aruco.<name>``)."""
        return FAMILIES[self.family][0]


def _one_line(err: ValidationError, source: str) -> str:
    e = err.errors()[0]
    loc = ".".join(str(p) for p in e["loc"]) or "<root>"
    msg = e["msg"].removeprefix("Value error, ")
    more = f" (and {len(err.errors()) - 1} more)" if len(err.errors()) > 1 else ""
    return f"bundle {source}: field '{loc}': {msg}{more}"


def parse_bundle(data, source: str = "<dict>") -> BundleConfig:
    """Validate a bundle mapping; BundleError (one line naming the source and field) when invalid."""
    try:
        return BundleConfig.model_validate(data if data is not None else {})
    except ValidationError as err:
        raise BundleError(_one_line(err, source)) from None


def load_bundle(path: str | Path = DEFAULT_BUNDLE) -> BundleConfig:
    """Load a bundle YAML (a path as given, or under ``configs/``); BundleError when invalid."""
    try:
        p = resolve_config_path(path, what="bundle file")
        data = load_yaml(p)
    except ConfigError as err:
        raise BundleError(" ".join(str(err).split())) from None
    if not isinstance(data, dict):
        raise BundleError(f"bundle {p}: expected a mapping with 'family' and 'tags'")
    return parse_bundle(data, str(p))


# --------------------------------------------------------------------------------------------
# Geometry (pure functions)
# --------------------------------------------------------------------------------------------


def _R2(yaw: float) -> np.ndarray:
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([[c, -s], [s, c]])


def _square_in_N(tag: TagConfig, half_side_m: float) -> np.ndarray:
    """(4, 2) corners TL TR BR BL in N's plane of a square centred on the tag, aligned with it."""
    h = half_side_m
    local = np.array([[-h, h], [h, h], [h, -h], [-h, -h]])
    return local @ _R2(tag.yaw).T + np.asarray(tag.center_in_N_m)


def tag_corners_in_N(tag: TagConfig) -> np.ndarray:
    """(4, 3) corners of the black border in N (m, z = 0), TL TR BR BL as the detector reports them
    (see the module docstring for the convention)."""
    xy = _square_in_N(tag, tag.side_m / 2.0)
    return np.hstack([xy, np.zeros((4, 1))])


def bundle_corners_in_N(bundle: BundleConfig, tag_ids=None) -> np.ndarray:
    """(4 n, 3) corners of the given tags (default: all, in layout order), 4 per tag, TL TR BR BL."""
    ids = bundle.ids if tag_ids is None else tag_ids
    return np.vstack([tag_corners_in_N(bundle.tag(i)) for i in ids])


def _quiet_square(tag: TagConfig) -> np.ndarray:
    return _square_in_N(tag, tag.side_m / 2.0 + QUIET_CELLS * tag.cell_m)


def _central_square(tag: TagConfig) -> np.ndarray:
    return _square_in_N(tag, tag.side_m / 8.0 * 2.0 / 2.0)  # 2 x 2 cells: half side = one cell


def _inside(points: np.ndarray, square: np.ndarray) -> bool:
    """All points (n, 2) inside the convex polygon ``square`` (4, 2, clockwise TL TR BR BL)."""
    for k in range(4):
        a, b = square[k], square[(k + 1) % 4]
        edge = b - a
        cross = edge[0] * (points[:, 1] - a[1]) - edge[1] * (points[:, 0] - a[0])
        if np.any(cross > _EPS_M):  # clockwise polygon: inside is to the right of each edge
            return False
    return True


def _separated(p: np.ndarray, q: np.ndarray) -> bool:
    """Two convex polygons (4, 2) do not overlap (touching counts as separated): separating axes."""
    for poly in (p, q):
        for k in range(4):
            edge = poly[(k + 1) % 4] - poly[k]
            axis = np.array([-edge[1], edge[0]])
            pa, qa = p @ axis, q @ axis
            if pa.max() <= qa.min() + _EPS_M or qa.max() <= pa.min() + _EPS_M:
                return True
    return False


def tag_relation(a: TagConfig, b: TagConfig) -> Literal["disjoint", "nested", "overlap"]:
    """'disjoint' (quiet zones apart), 'nested' (one, with its quiet zone, inside the other's
    central 2 x 2-cell region) or 'overlap' (anything else: an invalid layout)."""
    qa, qb = _quiet_square(a), _quiet_square(b)
    if _separated(qa, qb):
        return "disjoint"
    small, big = (a, b) if a.side_m <= b.side_m else (b, a)
    if _inside(_quiet_square(small), _central_square(big)):
        return "nested"
    return "overlap"


def bundle_extent_m(bundle: BundleConfig) -> tuple[float, float]:
    """Largest |x| and |y| (m) of any tag's quiet zone in N."""
    pts = np.vstack([_quiet_square(t) for t in bundle.tags])
    return float(np.abs(pts[:, 0]).max()), float(np.abs(pts[:, 1]).max())


# --------------------------------------------------------------------------------------------
# Top view
# --------------------------------------------------------------------------------------------


@lru_cache(maxsize=64)
def tag_bits(family: str, tag_id: int) -> np.ndarray:
    """(8, 8) uint8 of 0/255: the tag as drawn upright (row 0 at +y_T), one entry per cell."""
    import cv2

    dictionary = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, FAMILIES[family][0]))
    img = cv2.aruco.generateImageMarker(dictionary, tag_id, CELLS, borderBits=1)
    img.setflags(write=False)
    return img


def top_view_shape(bundle: BundleConfig, px_per_m: float, margin_m: float = 0.0) -> tuple[int, int]:
    """(H, W) of the top view: even, covering the quiet zones plus ``margin_m`` on every side."""
    _check_px_per_m(px_per_m)
    x_max, y_max = bundle_extent_m(bundle)
    half_w = math.ceil((x_max + margin_m) * px_per_m - 1e-9)
    half_h = math.ceil((y_max + margin_m) * px_per_m - 1e-9)
    return 2 * max(half_h, 1), 2 * max(half_w, 1)


def top_view_px_from_N(shape: tuple[int, int], px_per_m: float) -> np.ndarray:
    """(3, 3) homography: (x, y, 1) in N (m) -> OpenCV pixel coordinates (u, v, 1) of a top view of
    ``shape`` (H, W); pixel centres at integers."""
    h, w = shape
    k = float(px_per_m)
    return np.array([[k, 0.0, w / 2.0 - 0.5], [0.0, -k, h / 2.0 - 0.5], [0.0, 0.0, 1.0]])


def _check_px_per_m(px_per_m: float) -> None:
    if not (math.isfinite(px_per_m) and px_per_m > 0):
        raise ValueError(f"px_per_m must be finite and > 0, got {px_per_m}")


MAX_TOP_VIEW_PX = 30000
"""Largest side of a top view (pixels), so a typo in px_per_m cannot allocate gigabytes."""


def render_bundle_top_view(bundle: BundleConfig, px_per_m: float, margin_m: float = 0.0) -> np.ndarray:
    """The bundle seen from +z: (H, W) uint8, 0 black / 255 white, white outside the tags (geometry
    and metric extent in the module docstring). Larger tags are drawn first, so nested ones (with
    their white quiet zone) replace the centre of the tag around them."""
    import cv2

    shape = top_view_shape(bundle, px_per_m, margin_m)
    if max(shape) > MAX_TOP_VIEW_PX:
        raise ValueError(f"top view of {shape[1]}x{shape[0]} px is larger than {MAX_TOP_VIEW_PX} px: "
                         "lower px_per_m")
    img = np.full(shape, 255, np.uint8)
    px_from_N = top_view_px_from_N(shape, px_per_m)
    for tag in sorted(bundle.tags, key=lambda t: -t.side_m):
        # 10 x 10 source: quiet zone + 8 cells; source pixel (c, r) is a cell, centre at integers.
        src = np.full((CELLS + 2 * QUIET_CELLS,) * 2, 255, np.uint8)
        src[QUIET_CELLS:-QUIET_CELLS, QUIET_CELLS:-QUIET_CELLS] = tag_bits(bundle.family, tag.id)
        # cell coordinates from N: c = (x_T + s/2)/cell + 1 - 1/2 (source pixel centres), r likewise
        # with y_T flipped; x_T = R^T (p - centre).
        half = tag.side_m / 2.0 + QUIET_CELLS * tag.cell_m
        src_from_T = np.array([[1.0 / tag.cell_m, 0.0, half / tag.cell_m - 0.5],
                               [0.0, -1.0 / tag.cell_m, half / tag.cell_m - 0.5],
                               [0.0, 0.0, 1.0]])
        R = _R2(tag.yaw)
        T_from_N = np.eye(3)
        T_from_N[:2, :2] = R.T
        T_from_N[:2, 2] = -R.T @ np.asarray(tag.center_in_N_m)
        src_from_px = src_from_T @ T_from_N @ np.linalg.inv(px_from_N)
        # only the tag's bounding box of the canvas
        corners_px = cv2.perspectiveTransform(_quiet_square(tag)[None], px_from_N)[0]
        u0, v0 = np.floor(corners_px.min(axis=0)).astype(int) - 1
        u1, v1 = np.ceil(corners_px.max(axis=0)).astype(int) + 2
        u0, v0 = max(u0, 0), max(v0, 0)
        u1, v1 = min(u1, shape[1]), min(v1, shape[0])
        if u1 <= u0 or v1 <= v0:
            continue
        shift = np.array([[1.0, 0.0, u0], [0.0, 1.0, v0], [0.0, 0.0, 1.0]])
        M = (src_from_px @ shift)[:2]
        roi = np.ascontiguousarray(img[v0:v1, u0:u1])  # BORDER_TRANSPARENT keeps what lies outside
        img[v0:v1, u0:u1] = cv2.warpAffine(src, M, (u1 - u0, v1 - v0), dst=roi,
                                           flags=cv2.INTER_NEAREST | cv2.WARP_INVERSE_MAP,
                                           borderMode=cv2.BORDER_TRANSPARENT)
    return img


def nested_parents(bundle: BundleConfig) -> dict[int, int]:
    """child id -> id of the tag it is nested in (the smallest such tag), for every nested tag."""
    out: dict[int, int] = {}
    for child in bundle.tags:
        hosts = [t for t in bundle.tags if t.id != child.id and t.side_m > child.side_m
                 and tag_relation(child, t) == "nested"]
        if hosts:
            out[child.id] = min(hosts, key=lambda t: t.side_m).id
    return out


def exact_px_per_m(bundle: BundleConfig, at_least: float, limit: float = 1e6) -> float:
    """The smallest top-view resolution >= ``at_least`` (px/m) at which every cell edge of every
    tag lies on a pixel edge, so the binary top view has no quantization error at all (a texture at
    another resolution moves edges by up to half a pixel, e.g. 1.2 mm at 430 px/m: 0.1 px at 3 m for
    the simulated camera). Needs yaw 0 (mod 90 deg) and a layout on a common grid; returns
    ``at_least`` when there is no such resolution below ``limit``."""
    _check_px_per_m(at_least)
    edges = []
    for t in bundle.tags:
        if abs(((t.yaw_deg + 45.0) % 90.0) - 45.0) > 1e-9:
            return float(at_least)
        for axis in (0, 1):
            c = t.center_in_N_m[axis]
            edges.extend(c - t.side_m / 2 + k * t.cell_m for k in range(-QUIET_CELLS, CELLS + QUIET_CELLS + 1))
    edges_arr = np.asarray(edges)
    base = 1.0 / min(t.cell_m for t in bundle.tags)
    k = max(1, math.ceil(at_least / base - 1e-9))
    while k * base <= limit:
        K = k * base
        if np.all(np.abs(edges_arr * K - np.round(edges_arr * K)) < 1e-6):
            return float(K)
        k += 1
    return float(at_least)
