"""uav_agent.perception.detector on synthetic views of the shipped bundle: pose accuracy over range,
view tilt and position in the image (the issue's targets), the nested bundle from 0.15 m to 5 m,
rejections counted by reason, bad frames, and the covariance's calibration."""

import math

import cv2
import numpy as np
import pytest

from common.bundle import bundle_corners_in_N, tag_corners_in_N
from uav_agent.perception.config import PerceptionConfig
from uav_agent.perception.detector import REASONS, BundleDetector, so3_left_jacobian
from uav_agent.perception.types import CameraFrame


def _target_m(range_m: float) -> float:
    """The issue's position target: 3 cm up to 3 m, 2 % of the range beyond."""
    return 0.03 if range_m <= 3.0 else 0.02 * range_m


@pytest.fixture()
def detector(bundle, calib):
    return BundleDetector(bundle, calib)


# (view tilt, azimuth, off-axis angle, off-axis direction): the line of sight up to 60 deg from the
# bundle's normal; the bundle up to 60 deg off the optical axis ("max": as far as the tag stays whole
# in the image; 60 deg is the image corner with this lens, 61.7 deg, direction 38.5 deg there)
POSES = [(0, 0, 0, 0), (30, 40, 0, 0), (45, 100, 20, 200), (60, 0, 0, 0), (60, 135, 0, 0),
         (0, 0, "max", 0), (20, 60, "max", 38.5), (0, 0, "max", 218.5), (30, 200, "max", 141.5), (0, 0, "max", 90)]
RANGES = [0.5, 1.0, 2.0, 3.0, 4.0, 5.0]


def _max_off_axis(bundle, calib, r, tilt, az, direction, tag_id):
    """Largest off-axis angle (deg, <= 60, 0.5 deg steps) keeping the tag, its quiet zone and one more
    cell inside the image (OpenCV groups a tag's contour with its quiet zone's and drops both when
    the quiet zone's comes within minDistanceToBorder of the image border)."""
    from uav_agent.perception.synthetic import camera_pose_looking_at

    corners = tag_corners_in_N(bundle.tag(tag_id)) * 1.5
    best = 0.0
    for a in np.arange(0.0, 60.01, 0.5):
        R, p = camera_pose_looking_at(r, tilt, az, a, direction)
        pc = corners @ R.T + p
        if np.any(pc[:, 2] <= 0):
            break
        uv = calib.project_px(pc)
        if np.all(uv > 4) and np.all(uv[:, 0] < calib.width_px - 5) and np.all(uv[:, 1] < calib.height_px - 5):
            best = a
    return best


@pytest.mark.slow  # ~10 s on an idle core: 60 synthetic views
def test_pose_accuracy_grid(detector, view, rot_err_deg, bundle, calib):
    """Position <= 3 cm up to 3 m and <= 2 % beyond, orientation <= 2 deg, over 0.5-5 m, view tilts
    up to 60 deg and the bundle up to 60 deg off the optical axis (as far as it fits in the image:
    >= 52 deg toward the corners at 4-5 m) -- wherever the bundle is resolvable: everywhere except a
    60 deg view tilt beyond 3 m (cells < 1.6 px across; there the pose comes with an honest
    covariance, tested below)."""
    missed, bad, reached = [], [], {}
    for r in RANGES:
        for k, (tilt, az, off, off_dir) in enumerate(POSES):
            if off == "max":
                tag = 27 if r >= 1.0 else 379  # at 0.5 m the whole outer tag fits only near the centre
                off = _max_off_axis(bundle, calib, r, tilt, az, off_dir, tag)
                reached[(r, off_dir)] = off
            img, R, p = view(r, tilt, az, off, off_dir, noise=2.0, seed=k)
            d = detector.detect_image(img)
            resolvable = not (tilt >= 60 and r > 3.0)
            if d.pose is None:
                if resolvable:
                    missed.append((r, tilt, off, d.reason))
                continue
            dp = float(np.linalg.norm(d.pose.p_N_in_C - p))
            dR = rot_err_deg(d.pose.R_C_N, R)
            if resolvable and (dp > _target_m(r) or dR > 2.0):
                bad.append((r, tilt, off, round(dp * 100, 2), round(dR, 2)))
    assert not missed, missed
    assert not bad, bad
    assert min(reached[(r, d)] for r in (4.0, 5.0) for d in (38.5, 218.5)) >= 52.0, reached
    assert min(reached[(r, 0)] for r in (3.0, 4.0, 5.0)) >= 45.0, reached


def test_pose_accuracy_is_far_better_than_the_targets_where_resolved(detector, view, rot_err_deg):
    """Noise-free-ish views at 1-4 m: the edge-fitted corners give mm and sub-degree poses."""
    for r in (1.0, 2.0, 4.0):
        img, R, p = view(r, 30, 40, 10, 90)
        d = detector.detect_image(img)
        assert np.linalg.norm(d.pose.p_N_in_C - p) < 0.005 * r
        assert rot_err_deg(d.pose.R_C_N, R) < 0.6


def test_far_foreshortened_views_report_their_uncertainty(detector, view):
    """Beyond 3 m at a 60 deg tilt the cells are ~1.5 px across: the error grows (up to ~20 cm at
    5 m) and the covariance says so (normalized error squared below the chi2(6) 99.9 % point)."""
    for r, az in ((4.0, 90), (5.0, 37), (5.0, 0)):
        img, R, p = view(r, 60, az, seed=az)
        d = detector.detect_image(img)
        assert d.pose is not None, d.reason
        e = np.concatenate([cv2.Rodrigues(R @ d.pose.R_C_N.T)[0].ravel(), p - d.pose.p_N_in_C])
        assert e @ np.linalg.solve(d.pose.cov, e) < 22.5
        assert np.sqrt(np.trace(d.pose.cov[3:, 3:])) > 0.05  # not claiming cm accuracy there


def test_nested_bundle_far_mid_and_close(detector, view, rot_err_deg):
    # 5 m: only the outer tag is resolvable
    img, R, p = view(5.0, 20, 30)
    d = detector.detect_image(img)
    assert d.pose.tag_ids == (27,) and np.linalg.norm(d.pose.p_N_in_C - p) < 0.02
    # 1 m: outer and middle, both in one PnP
    img, R, p = view(1.0, 20, 30)
    d = detector.detect_image(img)
    assert d.pose.tag_ids == (27, 379) and d.pose.n_corners == 8
    # 0.5 m with the outer tag clipped by the image border: the middle tag alone
    img, R, p = view(0.5, 0, 0, 35, 0)
    d = detector.detect_image(img)
    assert 27 not in d.corners_px and 379 in d.pose.tag_ids, d.corners_px.keys()
    assert np.linalg.norm(d.pose.p_N_in_C - p) < 0.01 and rot_err_deg(d.pose.R_C_N, R) < 2.0
    # 0.15 m straight down: the outer tag fills more than the image; middle + inner
    img, R, p = view(0.15, 10, 0)
    d = detector.detect_image(img)
    assert d.pose.tag_ids == (379, 492), d.pose.tag_ids
    assert np.linalg.norm(d.pose.p_N_in_C - p) < 0.005 and rot_err_deg(d.pose.R_C_N, R) < 2.0


def test_detection_fields(detector, view, calib):
    img, R, p = view(2.0, 30, 40, 10, 90, seed=3)
    d = detector.detect(CameraFrame(stamp_s=12.5, image=img, seq=7))
    pose = d.pose
    assert d.reason == "" and d.stamp_s == pose.stamp_s == 12.5 and d.seq == pose.seq == 7 and d.detect_ms > 0
    assert pose.R_C_N.shape == (3, 3) and np.allclose(pose.R_C_N @ pose.R_C_N.T, np.eye(3))
    assert pose.cov.shape == (6, 6) and np.all(np.linalg.eigvalsh(pose.cov) > 0)
    x, y, z = pose.p_N_in_C
    assert pose.uv_px == pytest.approx((calib.fx_px * x / z, calib.fy_px * y / z))
    assert 0 <= pose.reprojection_error_px < 0.2
    assert set(d.corners_px) >= set(pose.tag_ids) and d.corners_px[27].shape == (4, 2)
    true = calib.project_px(tag_corners_in_N(detector.bundle.tag(27)) @ R.T + p)
    assert np.abs(d.corners_px[27] - true).max() < 0.3  # distorted image, TL TR BR BL


def test_mono8_and_bgr8_give_the_same_pose(detector, view):
    img, _, _ = view(2.0, 30, 40)
    a = detector.detect_image(img)
    b = detector.detect_image(cv2.cvtColor(img, cv2.COLOR_GRAY2BGR))
    c = detector.detect_image(img[:, :, None])
    np.testing.assert_allclose(a.pose.p_N_in_C, b.pose.p_N_in_C, atol=1e-9)
    np.testing.assert_allclose(a.pose.p_N_in_C, c.pose.p_N_in_C, atol=1e-9)


@pytest.mark.parametrize("image", [
    np.zeros((240, 320), np.uint8),              # size differs from the calibration's
    np.zeros((480, 640), np.float32),             # dtype
    np.zeros((0, 640), np.uint8),                 # empty
    np.zeros((480, 640, 4), np.uint8),            # channels
    "not an image",
])
def test_bad_frames_are_counted_never_raised(detector, image):
    d = detector.detect(CameraFrame(stamp_s=1.0, image=image))
    assert d.pose is None and d.reason == "bad_frame"
    assert detector.counters["bad_frame"] == 1 and detector.counters["frames"] == 1


def test_no_tags_and_reasons_are_counted(detector, calib):
    d = detector.detect_image(np.full((480, 640), 128, np.uint8))
    assert d.reason == "no_tags" and detector.counters["no_tags"] == 1
    assert set(REASONS) >= {"no_tags", "too_small", "too_few_corners", "reprojection", "range", "facing_away",
                            "behind_camera", "pnp_failed", "degenerate", "bad_frame"}


def _cfg(**pose):
    cfg = PerceptionConfig()
    for k, v in pose.items():
        setattr(cfg.pose, k, v)
    return cfg


def test_rejections_each_counted_by_reason(bundle, calib, view):
    far, _, _ = view(5.0, 20, 30)
    mid, _, _ = view(3.0, 20, 30)
    cases = [
        (_cfg(min_corners=8), far, "too_few_corners"),          # only the outer tag's 4 corners at 5 m
        (_cfg(min_tag_side_px=60.0), far, "too_small"),        # the outer tag spans ~24 px
        (_cfg(range_max_m=2.5), mid, "range"),
        (_cfg(range_min_m=3.5, range_max_m=10.0), mid, "range"),
        (_cfg(max_reprojection_error_px=1e-4), mid, "reprojection"),
    ]
    for cfg, img, reason in cases:
        det = BundleDetector(bundle, calib, cfg)
        d = det.detect_image(img)
        assert d.pose is None and d.reason == reason, (reason, d.reason)
        assert det.counters[reason] == 1 and det.counters["poses"] == 0
        assert d.corners_px  # the tags are still reported for telemetry


def test_reprojection_threshold_rejects_a_misplaced_corner(detector, view):
    """A corner 7 px off fails the reprojection check; when the tag it belongs to was not
    edge-refined and a refined tag remains, the pose comes from the refined tags alone, if they
    fit tightly (a single tag with the misplaced corner fits within 2 px, not within 0.5)."""
    img, _, p = view(1.0, 20, 30)
    tags = detector.detect_tags(img)
    assert set(tags) == {27, 379} and detector.estimate_pose(tags)[0].tag_ids == (27, 379)
    bad = dict(tags)
    bad[379] = tags[379] + [[6.0, -4.0], [0, 0], [0, 0], [0, 0]]
    pose, reason = detector.estimate_pose(bad)
    assert pose is None and reason == "reprojection"
    pose, reason = detector.estimate_pose(bad, unrefined={379})
    assert reason == "" and pose.tag_ids == (27,) and detector.counters["unrefined_dropped"] == 1
    assert np.linalg.norm(pose.p_N_in_C - p) < 0.01
    pose, reason = detector.estimate_pose(bad, unrefined={27})  # the misplaced tag was refined
    assert pose is None and reason == "reprojection"
    pose, reason = detector.estimate_pose(bad, unrefined={27, 379})  # no refined tag to keep
    assert pose is None and reason == "reprojection" and detector.counters["unrefined_dropped"] == 2


def test_a_mirrored_bundle_is_not_taken_for_the_bundle(detector, calib, bundle):
    """Corners in mirrored order (the bundle seen 'from behind', as in a mirror image) do not give
    a pose: the bundle would face away from the camera (or lie behind it)."""
    R = np.diag([1.0, -1.0, -1.0])
    p = np.array([0.1, -0.05, 2.0])
    tags = {27: calib.project_px(tag_corners_in_N(bundle.tag(27)) @ R.T + p)[[1, 0, 3, 2]]}
    pose, reason = detector.estimate_pose(tags)
    assert pose is None and reason in ("facing_away", "behind_camera", "reprojection"), reason


def test_so3_left_jacobian_matches_finite_differences():
    rng = np.random.default_rng(0)
    for _ in range(20):
        phi = rng.normal(size=3) * rng.uniform(0.0, 2.5)
        d = rng.normal(size=3) * 1e-6
        lhs = cv2.Rodrigues(phi + d)[0]
        rhs = cv2.Rodrigues(so3_left_jacobian(phi) @ d)[0] @ cv2.Rodrigues(phi)[0]
        assert np.abs(lhs - rhs).max() < 1e-11


def _nees(pose, R_true, p_true):
    e = np.concatenate([cv2.Rodrigues(R_true @ pose.R_C_N.T)[0].ravel(), p_true - pose.p_N_in_C])
    return float(e @ np.linalg.solve(pose.cov, e))


@pytest.mark.parametrize("residual_sigma", [False, True])
def test_covariance_is_calibrated_on_noisy_corners(bundle, calib, residual_sigma):
    """Known corner noise (sigma 0.3 px) on the true corners of outer + middle tags: the normalized
    error squared of [dphi, dp] (left perturbation, C) follows chi2(6): mean ~6, 95 % point ~12.6."""
    sigma = 0.3
    det = BundleDetector(bundle, calib, _cfg(corner_sigma_px=sigma if not residual_sigma else 0.01,
                                             corner_sigma_from_residual=residual_sigma))
    from uav_agent.perception.synthetic import camera_pose_looking_at

    rng = np.random.default_rng(42)
    nees = []
    for k in range(400):
        R, p = camera_pose_looking_at(rng.uniform(0.6, 1.5), rng.uniform(0, 50), rng.uniform(0, 360),
                                      rng.uniform(0, 25), rng.uniform(0, 360))
        tags = {i: calib.project_px(tag_corners_in_N(bundle.tag(i)) @ R.T + p) + rng.normal(0, sigma, (4, 2))
                for i in (27, 379)}
        pose, reason = det.estimate_pose(tags)
        assert pose is not None, reason
        nees.append(_nees(pose, R, p))
    nees = np.array(nees)
    if residual_sigma:  # sigma estimated from 10 dof per frame: heavier tails, same centre
        assert 4.5 < np.median(nees) < 7.5, np.median(nees)
    else:
        assert 5.3 < nees.mean() < 6.8, nees.mean()
        assert 10.5 < np.percentile(nees, 95) < 15.0, np.percentile(nees, 95)


def test_covariance_is_roughly_calibrated_on_rendered_frames(bundle, calib, view):
    """Whole pipeline on noisy synthetic frames (image noise 6 grey levels): with corner_sigma_px set
    to the corner scatter measured on a first set of frames, the normalized errors on another set
    spread like chi2(6) (median within a factor ~2 of 5.35)."""
    rng = np.random.default_rng(7)

    def frames(n, seed0):
        for k in range(n):
            yield view(rng.uniform(0.8, 3.0), rng.uniform(0, 45), rng.uniform(0, 360), rng.uniform(0, 30),
                       rng.uniform(0, 360), noise=6.0, seed=seed0 + k)

    det = BundleDetector(bundle, calib)
    errs = []
    for img, R, p in frames(12, 0):
        for i, c in det.detect_tags(img).items():
            errs.append(c - calib.project_px(tag_corners_in_N(bundle.tag(i)) @ R.T + p))
    sigma = float(np.concatenate(errs).std())
    assert 0.01 < sigma < 0.15
    det = BundleDetector(bundle, calib, _cfg(corner_sigma_px=sigma, corner_sigma_from_residual=False))
    nees = [_nees(d.pose, R, p) for img, R, p in frames(30, 100) if (d := det.detect_image(img)).pose is not None]
    assert len(nees) >= 28
    assert 2.5 < np.median(nees) < 11.0, (sigma, np.median(nees))


def test_a_bundle_of_disjoint_tags(calib, rot_err_deg):
    """A flat board of four tags (no nesting): every visible tag enters one PnP."""
    from common.bundle import parse_bundle
    from uav_agent.perception.synthetic import camera_pose_looking_at, synthetic_view

    b = parse_bundle({"tags": [{"id": i, "side_m": 0.15, "center_in_N_m": c}
                               for i, c in zip((3, 4, 5, 6), ((-0.1, 0.1), (0.1, 0.1), (0.1, -0.1), (-0.1, -0.1)))]})
    R, p = camera_pose_looking_at(1.2, 35, 70)
    img = synthetic_view(b, calib, R, p, noise_sigma=2.0, rng=np.random.default_rng(0))
    d = BundleDetector(b, calib).detect_image(img)
    assert d.pose.tag_ids == (3, 4, 5, 6) and d.pose.n_corners == 16
    assert np.linalg.norm(d.pose.p_N_in_C - p) < 0.005 and rot_err_deg(d.pose.R_C_N, R) < 0.5
    assert bundle_corners_in_N(b).shape == (16, 3)
    assert math.isfinite(d.pose.reprojection_error_px)


def test_a_stream_is_tracked_and_tracking_finds_what_a_full_search_finds(bundle, calib, view):
    """Consecutive frames (seq + 1, within track_max_gap_s) are searched around the last tags; on a
    moving view the tracked pose equals a cold detector's to the tracking's own resolution, and a
    frame out of sequence, a long gap or a lost bundle falls back to the whole-frame search."""
    cfg = PerceptionConfig()
    tracked, cold = BundleDetector(bundle, calib, cfg), BundleDetector(bundle, calib, cfg)
    rate_hz = 30.0
    for i in range(12):
        img, R, p = view(2.0 - 0.05 * i, 20 + i, 30 + 2 * i, 5 + 0.5 * i, 40, seed=i)
        a = tracked.detect(CameraFrame(stamp_s=i / rate_hz, image=img, seq=i + 1))
        b = cold.detect(CameraFrame(stamp_s=0.0, image=img, seq=0))
        assert a.pose is not None and b.pose is not None, (a.reason, b.reason)
        assert a.pose.tag_ids == b.pose.tag_ids
        np.testing.assert_allclose(a.pose.p_N_in_C, b.pose.p_N_in_C, atol=2e-3)
        assert np.linalg.norm(a.pose.p_N_in_C - p) < 0.02
    assert tracked.counters["tracked_frames"] >= 12 - 1 - 12 // cfg.detector.full_frame_every - 1
    assert cold.counters["tracked_frames"] == 0  # seq 0 again and again is not a stream
    n = tracked.counters["tracked_frames"]
    img, _, _ = view(1.8, 20, 30)
    tracked.detect(CameraFrame(stamp_s=12 / rate_hz, image=img, seq=20))  # frames dropped: no tracking
    tracked.detect(CameraFrame(stamp_s=10.0, image=img, seq=21))  # a long gap: no tracking
    assert tracked.counters["tracked_frames"] == n
    # the bundle gone from where it was: the track is lost, the whole frame finds it elsewhere
    tracked.detect(CameraFrame(stamp_s=10.0 + 1 / rate_hz, image=img, seq=22))
    moved, _, p = view(1.8, 20, 30, 25, 200)
    lost = tracked.counters["track_lost"]
    d = tracked.detect(CameraFrame(stamp_s=10.0 + 2 / rate_hz, image=moved, seq=23))
    assert tracked.counters["track_lost"] == lost + 1
    assert d.pose is not None and np.linalg.norm(d.pose.p_N_in_C - p) < 0.02


def test_the_one_window_first_pass_gives_the_full_search_pose(bundle, calib, view, rot_err_deg):
    """A full-frame search thresholds with one window first (``first_pass_win_size_px``): where it
    finds a tag with cells of >= ``first_pass_min_cell_px`` the pose is that of the every-window
    search (same corners after the edge fit); a steep far tag is searched with every window."""
    cfg = PerceptionConfig()
    assert cfg.detector.first_pass_win_size_px is not None
    every = BundleDetector(bundle, calib, cfg.model_copy(update={"detector": cfg.detector.model_copy(
        update={"first_pass_win_size_px": None})}))
    first = BundleDetector(bundle, calib, cfg)
    for r, tilt, az in ((1.0, 20, 30), (2.5, 30, 20), (3.0, 45, 100)):
        img, R, p = view(r, tilt, az, seed=int(10 * r))
        a, b = first.detect_image(img), every.detect_image(img)
        assert a.pose is not None and b.pose is not None
        assert a.pose.tag_ids == b.pose.tag_ids
        assert np.linalg.norm(a.pose.p_N_in_C - b.pose.p_N_in_C) < 2e-3
        assert rot_err_deg(a.pose.R_C_N, b.pose.R_C_N) < 0.2
        assert np.linalg.norm(a.pose.p_N_in_C - p) <= _target_m(r)
    assert first.counters["first_pass_missed"] == first.counters["first_pass_small"] == 0
    img, _, _ = view(5.0, 60, 37, seed=37)  # cells ~1.5 px across the tilt: every window
    first.detect_image(img)
    assert first.counters["first_pass_small"] + first.counters["first_pass_missed"] == 1


def test_a_faint_print_is_found_by_every_window_after_the_first_pass(bundle, calib, view):
    """The first pass (of a whole frame, and of a tracked region) thresholds with one window and a
    larger constant (``first_pass_thresh_constant``) than every window's: a print whose black and
    white differ by little more than that constant is missed by it and found by every window, at
    the same accuracy as a print at full contrast, and a stream of it is still tracked."""
    dc = PerceptionConfig().detector
    assert dc.first_pass_thresh_constant > dc.adaptive_thresh_constant
    for contrast, first_pass_finds in ((190, True), (24, False)):
        det = BundleDetector(bundle, calib)
        for seq, r in enumerate((2.0, 1.98)):
            img, R, p = view(r, 20, 30, noise=1.0, seed=seq, black=110 - contrast // 2, white=110 + contrast // 2)
            d = det.detect(CameraFrame(stamp_s=seq / 30.0, image=img, seq=seq + 1))
            assert d.pose is not None, d.reason
            assert np.linalg.norm(d.pose.p_N_in_C - p) <= _target_m(r)
        assert det.counters["first_pass_missed"] == (0 if first_pass_finds else 1)  # the whole frame once
        assert det.counters["tracked_frames"] == 1 and det.counters["track_lost"] == 0


def test_the_first_pass_window_must_be_odd():
    from uav_agent.perception.config import TagDetectorConfig

    with pytest.raises(ValueError, match="first_pass_win_size_px must be odd"):
        TagDetectorConfig(first_pass_win_size_px=8)
    assert TagDetectorConfig(first_pass_win_size_px=None).first_pass_win_size_px is None
