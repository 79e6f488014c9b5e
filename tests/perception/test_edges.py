"""uav_agent.perception.edges: corners from fitted edges on analytically rendered (area-integrated)
squares -- unbiased whatever the sub-pixel phase, with perspective, blur and lens distortion."""

import cv2
import numpy as np
import pytest

from common.camera import CameraCalibration
from common.config import CameraConfig
from uav_agent.perception.edges import EdgeRefiner, refine_tag_corners

SS = 8


def _tag_like(corners: np.ndarray, shape=(480, 640)) -> np.ndarray:
    """A tag-like square (black border 1 cell, white inside, white quiet zone 1 cell, grey around)
    with the given outer corners (TL TR BR BL, pixel centres at integers), area-integrated (8x8)."""
    h, w = shape
    sq = np.array([[0, 0], [8, 0], [8, 8], [0, 8]], np.float32)
    H = cv2.getPerspectiveTransform(sq, corners.astype(np.float32))
    Hinv = np.linalg.inv(H)
    centre = corners.mean(axis=0)
    box = centre + (corners - centre) * 1.6                      # quiet zone and some background
    x0, y0 = np.maximum(np.floor(box.min(axis=0)).astype(int), 0)
    x1, y1 = np.minimum(np.ceil(box.max(axis=0)).astype(int) + 1, [w, h])
    u = x0 + (np.arange((x1 - x0) * SS) + 0.5) / SS - 0.5
    v = y0 + (np.arange((y1 - y0) * SS) + 0.5) / SS - 0.5
    U, V = np.meshgrid(u, v)
    q = np.stack([U, V, np.ones_like(U)], axis=-1) @ Hinv.T
    a, b = q[..., 0] / q[..., 2], q[..., 1] / q[..., 2]
    sub = np.full(U.shape, 110.0, np.float32)
    sub[(a >= -1) & (a < 9) & (b >= -1) & (b < 9)] = 220.0   # quiet zone
    sub[(a >= 0) & (a < 8) & (b >= 0) & (b < 8)] = 30.0      # black border
    sub[(a >= 1) & (a < 7) & (b >= 1) & (b < 7)] = 220.0     # "data"
    img = np.full((h, w), 110.0, np.float32)
    img[y0:y1, x0:x1] = cv2.resize(sub, (x1 - x0, y1 - y0), interpolation=cv2.INTER_AREA)
    return img


def _exact_axis_tag(x0: float, y0: float, side: float, shape=(480, 640)) -> np.ndarray:
    """The same tag-like square, axis-aligned, with exact pixel-area coverage (pixel i spans
    [i - 0.5, i + 0.5]): products of 1-D overlaps, no supersampling error at all."""
    h, w = shape

    def cover(n, lo, hi):
        i = np.arange(n)
        return np.clip(np.minimum(i + 0.5, hi) - np.maximum(i - 0.5, lo), 0.0, 1.0)

    def square(k0, k1):  # cells k0..k1 of the 8-cell tag (quiet zone -1..9)
        c = side / 8.0
        return np.outer(cover(h, y0 + k0 * c, y0 + k1 * c), cover(w, x0 + k0 * c, x0 + k1 * c))

    return 110.0 + 110.0 * square(-1, 9) - 190.0 * square(0, 8) + 190.0 * square(1, 7)


@pytest.fixture(scope="module")
def pinhole():
    return CameraCalibration.from_camera_config(CameraConfig())


@pytest.mark.parametrize("phase", [0.0, 0.25, 0.5, 0.75])
@pytest.mark.parametrize("side", [24.3, 41.0])
def test_unbiased_for_any_subpixel_phase(pinhole, phase, side):
    x0, y0 = 300.0 + phase, 200.0 + 0.37 * phase
    true = np.array([[x0, y0], [x0 + side, y0], [x0 + side, y0 + side], [x0, y0 + side]])
    img = np.round(_exact_axis_tag(x0, y0, side)).astype(np.uint8)
    init = true + np.array([[0.6, 0.4], [-0.5, 0.6], [-0.4, -0.5], [0.5, -0.3]])  # contour-like start
    out = refine_tag_corners(img, init, pinhole)
    assert out is not None
    assert np.abs(out - true).max() < 0.05, out - true


def test_perspective_blur_and_noise(pinhole):
    true = np.array([[250.3, 180.6], [371.2, 201.4], [362.8, 290.1], [240.4, 262.7]])  # strong perspective
    img = _tag_like(true)
    rng = np.random.default_rng(0)
    img = cv2.GaussianBlur(img, (0, 0), 0.8) + rng.normal(0, 3.0, img.shape)
    img = np.clip(np.round(img), 0, 255).astype(np.uint8)
    out = refine_tag_corners(img, true + rng.uniform(-1.0, 1.0, (4, 2)), pinhole)
    assert out is not None and np.abs(out - true).max() < 0.15  # rendering: 1/8 px supersampling


def test_lens_distortion_is_undone_before_fitting_lines(calib):
    """A big tag near the image corner, whose sides are curved in the distorted image: the corners
    come from lines fitted in the pinhole image, then distorted back."""
    # the tag in the pinhole (undistorted) image, then the lens applied to the whole image
    true_pin = np.array([[420.0, 300.0], [600.0, 320.0], [590.0, 460.0], [410.0, 440.0]])
    pin_img = _tag_like(true_pin, (560, 720))  # margin: the distorted image sees beyond 640 x 480
    mx, my = calib.distorted_to_pinhole_map()
    img = cv2.remap(pin_img, mx, my, cv2.INTER_LINEAR)
    img = np.clip(np.round(img), 0, 255).astype(np.uint8)
    rays = np.column_stack([true_pin, np.ones(4)]) @ np.linalg.inv(calib.K).T
    true = calib.project_px(rays)
    out = refine_tag_corners(img, true + 0.8, calib)
    assert out is not None and np.abs(out - true).max() < 0.15, out - true
    # fitting lines in the distorted image would be off by more (the sides sag there)
    plain = refine_tag_corners(img, true + 0.8, calib.with_distortion(np.zeros(5)))
    assert plain is None or np.abs(plain - true).max() > 2 * np.abs(out - true).max()


def test_refuses_what_it_cannot_fit(pinhole):
    flat = np.full((480, 640), 128, np.uint8)
    c = np.array([[300.0, 200.0], [340.0, 200.0], [340.0, 240.0], [300.0, 240.0]])
    assert refine_tag_corners(flat, c, pinhole) is None                       # no contrast
    assert refine_tag_corners(flat, c[:, :] * [1, 1] / 20.0, pinhole) is None  # a 2 px "tag"
    ref = EdgeRefiner(pinhole)
    out, ok = ref.refine(flat, np.stack([c, c + 50]))
    assert not ok.any() and np.array_equal(out, np.stack([c, c + 50]))      # inputs returned
    out, ok = ref.refine(flat, np.zeros((0, 4, 2)))
    assert out.shape == (0, 4, 2) and ok.shape == (0,)


def test_refuses_a_side_that_is_not_one_straight_edge(pinhole):
    """Edge points scattering about their line by more than ``max_line_rms_cells`` (a side with a
    notched, stepped edge) leave the tag unrefined; the same tag with straight sides is refined."""
    side = 40.0
    x0, y0 = 300.3, 200.6
    c = np.array([[x0, y0], [x0 + side, y0], [x0 + side, y0 + side], [x0, y0 + side]]) - 0.5
    straight = _exact_axis_tag(x0 - 0.5, y0 - 0.5, side)
    stepped = straight.copy()
    top = int(round(y0 - 0.5))
    for k, u in enumerate(range(int(x0) + 6, int(x0 + side) - 6, 4)):  # the top edge 1.5 px up, every other 4 px
        if k % 2 == 0:
            stepped[top - 2:top, u:u + 4] = 30.0
    ref = EdgeRefiner(pinhole)
    out, ok = ref.refine(np.clip(straight, 0, 255).astype(np.uint8), c[None])
    assert ok[0] and np.max(np.abs(out[0] - c)) < 0.1
    _, ok = ref.refine(np.clip(stepped, 0, 255).astype(np.uint8), c[None])
    assert not ok[0]
    _, ok = EdgeRefiner(pinhole, max_line_rms_cells=10.0).refine(np.clip(stepped, 0, 255).astype(np.uint8), c[None])
    assert ok[0]  # it is the scatter check that refuses it
