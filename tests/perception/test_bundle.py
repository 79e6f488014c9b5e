"""common.bundle: layout validation, the corner convention (checked with the real detector), the
top view's geometry and scale, and the nested ids' bit design."""

import math

import cv2
import numpy as np
import pytest

from common.bundle import (CELLS, BundleError, bundle_extent_m, exact_px_per_m, load_bundle, nested_parents,
                           parse_bundle, render_bundle_top_view, tag_bits, tag_corners_in_N, tag_relation,
                           top_view_px_from_N, top_view_shape)

D36 = cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_APRILTAG_36h11)


def _tags(*specs):
    return {"family": "tag36h11", "tags": [dict(zip(("id", "side_m", "center_in_N_m", "yaw_deg"), s)) for s in specs]}


def test_default_bundle_is_the_nested_5_to_1_bundle(bundle):
    sides = {t.id: t.side_m for t in bundle.tags}
    assert sides == {27: 0.5, 379: 0.1, 492: 0.02}
    assert all(t.center_in_N_m == (0.0, 0.0) and t.yaw_deg == 0.0 for t in bundle.tags)
    assert nested_parents(bundle) == {379: 27, 492: 379}
    assert bundle_extent_m(bundle) == pytest.approx((0.3125, 0.3125))  # 0.5 m + one 62.5 mm cell each side


@pytest.mark.parametrize("data, words", [
    (_tags((1, 0.2, (0, 0), 0), (1, 0.2, (1, 0), 0)), ["duplicate tag id 1"]),
    ({"family": "tag25h9", "tags": [{"id": 1, "side_m": 0.2}]}, ["family"]),
    (_tags((1, 0.0, (0, 0), 0)), ["side_m", "greater than 0"]),
    (_tags((1, -0.1, (0, 0), 0)), ["side_m"]),
    (_tags((1, float("nan"), (0, 0), 0)), ["side_m"]),
    (_tags((1, 0.2, (0, 0), 0), (2, 0.2, (0.1, 0), 0)), ["tags 1 and 2 overlap"]),        # partial overlap
    (_tags((1, 0.2, (0, 0), 0), (2, 0.2, (0.22, 0), 0)), ["overlap"]),                    # quiet zones overlap
    (_tags((1, 0.5, (0, 0), 0), (2, 0.11, (0, 0), 0)), ["overlap"]),                      # too big to nest
    (_tags((1, 0.5, (0, 0), 0), (2, 0.1, (0.05, 0), 0)), ["overlap"]),                    # off the central cells
    (_tags((700, 0.2, (0, 0), 0)), ["not in tag36h11"]),
    ({"family": "tag36h11", "tags": []}, ["tags"]),
    ({"family": "tag36h11", "tags": [{"id": 1, "side_m": 0.2, "colour": "red"}]}, ["colour"]),
])
def test_invalid_layouts_are_one_line_errors(data, words):
    with pytest.raises(BundleError) as err:
        parse_bundle(data, "test.yaml")
    msg = str(err.value)
    assert "\n" not in msg and msg.startswith("bundle test.yaml: field")
    for w in words:
        assert w in msg


def test_valid_layouts_nested_and_disjoint():
    b = parse_bundle(_tags((1, 0.5, (0, 0), 0), (2, 0.1, (0, 0), 0), (3, 0.02, (0, 0), 0), (4, 0.2, (0.5, 0), 0)))
    assert nested_parents(b) == {2: 1, 3: 2}
    assert tag_relation(b.tag(1), b.tag(4)) == "disjoint"   # 0.3125 + 0.125 <= 0.5: quiet zones touch at most
    assert tag_relation(b.tag(1), b.tag(2)) == "nested"
    # a rotated tag nested in the central region is fine too (its quiet square fits)
    parse_bundle(_tags((1, 0.5, (0, 0), 0), (2, 0.07, (0, 0), 45)))


def test_load_bundle_errors_name_the_file(tmp_path):
    bad = tmp_path / "b.yaml"
    bad.write_text("family: tag36h11\ntags:\n  - {id: 3, side_m: 0.2}\n  - {id: 3, side_m: 0.1, center_in_N_m: [1, 0]}\n")
    with pytest.raises(BundleError, match=r"b\.yaml.*duplicate tag id 3"):
        load_bundle(bad)
    bad.write_text("tags: [unclosed\n")
    with pytest.raises(BundleError, match="malformed YAML"):
        load_bundle(bad)
    with pytest.raises(BundleError, match="not found"):
        load_bundle(tmp_path / "missing.yaml")


def test_corner_convention_matches_the_detector_on_the_top_view():
    """Looking down from +z with N's +x to the image right is exactly the top view (image up =
    +y_N): the detector's corners, in its order, are tag_corners_in_N mapped to the image, for any
    yaw and position."""
    b = parse_bundle(_tags((5, 0.3, (0.0, 0.0), 0), (9, 0.2, (0.45, 0.1), 90), (12, 0.2, (-0.4, -0.2), 30)))
    K = 1000.0
    img = render_bundle_top_view(b, K, margin_m=0.05)
    px_from_N = top_view_px_from_N(img.shape, K)
    params = cv2.aruco.DetectorParameters()
    params.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_SUBPIX
    corners, ids, _ = cv2.aruco.ArucoDetector(D36, params).detectMarkers(cv2.GaussianBlur(img, (0, 0), 1.0))
    assert sorted(ids.ravel()) == [5, 9, 12]
    for c, i in zip(corners, ids.ravel()):
        expected = cv2.perspectiveTransform(tag_corners_in_N(b.tag(int(i)))[None, :, :2], px_from_N)[0]
        assert np.abs(c[0] - expected).max() < 1.5, (i, c[0], expected)


def test_tag_corners_in_N_order_and_shape(bundle):
    c = tag_corners_in_N(bundle.tag(27))
    assert c.shape == (4, 3) and np.all(c[:, 2] == 0)
    np.testing.assert_allclose(c[:, :2], [[-0.25, 0.25], [0.25, 0.25], [0.25, -0.25], [-0.25, -0.25]])
    rotated = parse_bundle(_tags((1, 0.2, (1.0, 2.0), 90))).tag(1)
    np.testing.assert_allclose(tag_corners_in_N(rotated)[0, :2], [1.0 - 0.1, 2.0 - 0.1], atol=1e-12)  # TL turned to -x,-y


@pytest.mark.parametrize("K", [400.0, 1234.5])
def test_top_view_extent_scale_and_orientation(bundle, K):
    img = render_bundle_top_view(bundle, K)
    h, w = img.shape
    assert img.dtype == np.uint8 and (h, w) == top_view_shape(bundle, K) and h % 2 == 0 and w % 2 == 0
    assert w == 2 * math.ceil(0.3125 * K - 1e-9)
    # a row through the outer tag's black border band (y = -0.22 m): black exactly over the tag's side
    black_cols = np.flatnonzero(img[h // 2 + int(0.22 * K)] < 128)
    side_px = black_cols.max() - black_cols.min() + 1
    assert abs(side_px - 0.5 * K) <= 1.0
    # centre of the tag at the image centre (N's origin), white outside (quiet zone at the border)
    assert abs((black_cols.max() + black_cols.min() + 1) / 2 - w / 2) <= 0.5
    assert np.all(img[0] == 255) and np.all(img[:, 0] == 255) and np.all(img[-1] == 255)
    assert set(np.unique(img)) <= {0, 255}


def test_top_view_pixels_follow_the_documented_mapping(bundle):
    """Pixel (column i, row j) covers x in [(i - W/2)/K, (i+1-W/2)/K], y in [(H/2-j-1)/K, (H/2-j)/K]:
    the colour of every pixel is the tag bit under its centre."""
    K = 320.0  # 20 px per outer cell: cell edges on pixel edges
    img = render_bundle_top_view(bundle, K)
    h, w = img.shape
    bits = tag_bits("tag36h11", 27)
    cell = 0.5 / CELLS
    rng = np.random.default_rng(1)
    for _ in range(200):
        i, j = rng.integers(0, w), rng.integers(0, h)
        x, y = (i + 0.5 - w / 2) / K, (h / 2 - j - 0.5) / K
        col, r = math.floor((x + 0.25) / cell), math.floor((0.25 - y) / cell)
        if 0 <= col < 8 and 0 <= r < 8 and not (3 <= col <= 4 and 3 <= r <= 4):  # outside the nested middle
            assert img[j, i] == bits[r, col], (i, j)
        elif not (0 <= col < 8 and 0 <= r < 8):
            assert img[j, i] == 255
    # +y up: the tag's top row (row 0 of its bits) is at the top of the image
    H = top_view_px_from_N(img.shape, K)
    u, v, _ = H @ [0.0, 0.25 - cell / 2, 1.0]
    assert v < h / 2 and img[int(round(v)), int(round(u))] == bits[0, 4]


def test_top_view_rejects_silly_scales(bundle):
    with pytest.raises(ValueError, match="px_per_m"):
        render_bundle_top_view(bundle, 0.0)
    with pytest.raises(ValueError, match="larger than"):
        render_bundle_top_view(bundle, 1e6)


def test_exact_px_per_m_puts_cell_edges_on_pixel_edges(bundle):
    K = exact_px_per_m(bundle, 430.0)
    assert K == 800.0  # the inner tag's cell is 2.5 mm: multiples of 400 px/m, >= 430
    assert exact_px_per_m(bundle, 800.0) == 800.0
    rotated = parse_bundle(_tags((1, 0.2, (0, 0), 30)))
    assert exact_px_per_m(rotated, 430.0) == 430.0  # no such resolution for a turned tag


def _quadrant_reads(bits6):
    """What a 2 x 2-cell region holding a nested tag (plus quiet zone) reads as, per quadrant, at low
    resolution: white iff the quadrant (quiet zone L, border L, 3 x 3 data) is more than half white."""
    out = []
    for r0, c0 in ((0, 0), (0, 3), (3, 0), (3, 3)):
        k9 = int(bits6[r0:r0 + 3, c0:c0 + 3].sum())
        out.append((k9, 1 if (9 + k9) / 25 > 0.5 else 0))
    return out


def test_nested_ids_central_bits_match_what_the_nested_tag_reads_as(bundle):
    """configs/bundle.yaml's design: each host tag's central 2 x 2 data bits equal the quadrant reads
    of the tag nested there, and every quadrant is far from half white (<= 3 or >= 6 of 9)."""
    for child, parent in nested_parents(bundle).items():
        child_bits = (tag_bits("tag36h11", child)[1:7, 1:7] > 0).astype(int)
        parent_bits = (tag_bits("tag36h11", parent)[1:7, 1:7] > 0).astype(int)
        reads = _quadrant_reads(child_bits)
        assert [b for _, b in reads] == [parent_bits[2, 2], parent_bits[2, 3], parent_bits[3, 2], parent_bits[3, 3]]
        assert all(k <= 3 or k >= 6 for k, _ in reads), reads


def _outer_decodes(view, outer_id, bundle, max_bits):
    """Views (3-5 m, the middle tag unresolved) in which the real detector reads ``outer_id`` with
    at most ``max_bits`` corrected bits (a dictionary of that id alone, so nothing else interferes)."""
    base = D36
    params = cv2.aruco.DetectorParameters()
    params.errorCorrectionRate = max_bits / base.maxCorrectionBits
    det = cv2.aruco.ArucoDetector(cv2.aruco.Dictionary(base.bytesList[[outer_id]], 6, base.maxCorrectionBits), params)
    cases = [(r, t, a) for r in (3.0, 4.0, 5.0) for t in (0.0, 30.0) for a in (0.0, 45.0)]
    found = 0
    for r, t, a in cases:
        img, _, _ = view(r, t, a, bundle=bundle)
        _, ids, _ = det.detectMarkers(img)
        found += ids is not None and len(ids) > 0  # OpenCV 5: an empty array when none
    return found, len(cases)


def test_the_outer_tag_reads_with_a_bit_to_spare_while_the_middle_is_unresolved(bundle, view):
    """The shipped ids: with the middle tag a few pixels wide, the outer tag needs at most 2 of the 3
    correctable bits in every view (mostly none: 14 of 18 such views measured); a control bundle whose
    outer tag has the complementary central bits mostly needs more than 2."""
    found, n = _outer_decodes(view, 27, bundle, max_bits=2)
    assert found == n, f"{found}/{n}"
    reads = [b for _, b in _quadrant_reads((tag_bits("tag36h11", 379)[1:7, 1:7] > 0).astype(int))]
    control = next(i for i in range(587) if i not in (27, 379, 492) and all(
        int(tag_bits("tag36h11", i)[1 + r, 1 + c] > 0) != b for (r, c), b in zip(((2, 2), (2, 3), (3, 2), (3, 3)), reads)))
    mismatched = parse_bundle(_tags((control, 0.5, (0, 0), 0), (379, 0.1, (0, 0), 0), (492, 0.02, (0, 0), 0)))
    found_control, _ = _outer_decodes(view, control, mismatched, max_bits=2)
    assert found_control <= n // 2, f"control {found_control}/{n}"
