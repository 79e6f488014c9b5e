"""AprilTag-bundle detection and the bundle's pose in the camera (one PnP over all visible tags).

``BundleDetector(bundle, calib, cfg).detect(frame) -> Detection`` (``types.Detection``):

1. the frame is checked against the calibration (size, dtype, channels): a bad frame gives
   ``reason = 'bad_frame'`` and is counted, never raised;
2. ``cv2.aruco.ArucoDetector`` (DICT_APRILTAG_36h11 restricted to the bundle's ids, sub-pixel
   corners) finds the tags, top-down through the nesting levels (``detect_tags``): OpenCV 5.1 never
   identifies a candidate that contains an identified marker (its candidate tree skips the
   parents of identified markers), so with the whole family the nested middle tag, once read,
   hides the outer tag. One detector per nesting level knows only that level's ids: the
   full-frame pass finds the top-level tags, then each found tag's nested tags are looked for in
   the small region the parent predicts (scaled so the child spans ``nested_roi_side_px``), and
   only when no top-level tag is found does a full-frame pass look for the next level.
   An id seen twice is dropped (ambiguous);
3. each tag's corners are re-located from its four fitted edges (``edges.EdgeRefiner``:
   cornerSubPix alone is biased inward by 0.2-0.6 px on these L-shaped corners);
4. one PnP over every corner: SQPnP on the undistorted corners, then Levenberg-Marquardt
   (``cv2.solvePnPRefineLM``) on the distorted corners with the lens model, so the fit minimises
   the reprojection error in the image the corners were measured in;
5. checks, each counted by reason: only tags under ``min_tag_side_px`` ('too_small'), too few corners, PnP failure, any corner behind the camera,
   the bundle seen from behind, range outside [range_min_m, range_max_m], RMS reprojection error
   above the threshold (after one refit over the edge-refined tags alone, ``estimate_pose``), a
   singular covariance.

Covariance (``BundlePose.cov``, 6 x 6, [dphi, dp] in C, R_C_N_true = Exp(dphi) R_C_N,
p_N_in_C_true = p_N_in_C + dp): Gauss-Newton, sigma^2 (J^T J)^-1 with J the Jacobian of the
distorted projections with respect to OpenCV's (rvec, tvec), mapped to the left perturbation with
the SO(3) left Jacobian: R(rvec + d) = Exp(J_l(rvec) d) R(rvec), so dphi = J_l d and
cov = T C T^T, T = blockdiag(J_l(rvec), I). sigma: ``corner_sigma_px``, or the residual's RMS
scaled to its degrees of freedom when larger (and when 2 n - 6 >= min_dof_for_residual_sigma); the
corners of a tag whose edge refinement failed get ``unrefined_corner_sigma_px`` (sandwich form).
"""

from __future__ import annotations

import collections
import math
import time

import numpy as np

from common.bundle import CELLS, QUIET_CELLS, BundleConfig, nested_parents, tag_corners_in_N
from common.camera import CameraCalibration
from uav_agent.perception.edges import EdgeRefiner
from uav_agent.perception.config import BundlePoseConfig, PerceptionConfig, TagDetectorConfig
from uav_agent.perception.types import BundlePose, CameraFrame, Detection

REASONS = ("bad_frame", "no_tags", "too_small", "too_few_corners", "pnp_failed", "behind_camera", "facing_away",
           "range", "reprojection", "degenerate")
"""Every ``Detection.reason`` a frame without a pose can carry ('' when there is a pose)."""

_REFINEMENT = {"none": "CORNER_REFINE_NONE", "subpix": "CORNER_REFINE_SUBPIX",
               "contour": "CORNER_REFINE_CONTOUR", "apriltag": "CORNER_REFINE_APRILTAG"}


def frame_problem(image, width_px: int | None = None, height_px: int | None = None) -> str:
    """'' when ``image`` is a usable mono8 (H, W) / bgr8 (H, W, 3) uint8 frame of the given size,
    else a short reason ('empty', 'dtype float32', 'shape (…)', 'size 320x240, calibration 640x480')."""
    if not isinstance(image, np.ndarray):
        return f"not an array ({type(image).__name__})"
    if image.size == 0:
        return "empty"
    if image.dtype != np.uint8:
        return f"dtype {image.dtype}, expected uint8"
    if not (image.ndim == 2 or (image.ndim == 3 and image.shape[2] in (1, 3))):
        return f"shape {image.shape}, expected (H, W) or (H, W, 3)"
    if width_px is not None and (image.shape[1], image.shape[0]) != (width_px, height_px):
        return f"size {image.shape[1]}x{image.shape[0]}, calibration {width_px}x{height_px}"
    return ""


_PREVIOUS_CORNER = np.array([3, 0, 1, 2])  # corner k's neighbour k - 1 (TL TR BR BL, cyclic)


def _side_lengths_px(corners_px: np.ndarray) -> np.ndarray:
    """The four side lengths (px) of a tag's (4, 2) corners."""
    c = np.asarray(corners_px, float).reshape(4, 2)
    d = c - c[_PREVIOUS_CORNER]
    return np.sqrt(d[:, 0] * d[:, 0] + d[:, 1] * d[:, 1])


def tag_side_px(corners_px: np.ndarray) -> float:
    """Mean side length (px) of a tag's (4, 2) corners."""
    return float(np.mean(_side_lengths_px(corners_px)))


def to_gray(image: np.ndarray) -> np.ndarray:
    import cv2

    if image.ndim == 2:
        return image
    if image.shape[2] == 1:
        return image[:, :, 0]
    return cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)


def so3_left_jacobian(phi: np.ndarray) -> np.ndarray:
    """J_l(phi) (3, 3): Exp(phi + d) ~= Exp(J_l(phi) d) Exp(phi) for small d (rad)."""
    phi = np.asarray(phi, float).reshape(3)
    th = float(np.linalg.norm(phi))
    W = np.array([[0.0, -phi[2], phi[1]], [phi[2], 0.0, -phi[0]], [-phi[1], phi[0], 0.0]])
    if th < 1e-6:
        return np.eye(3) + 0.5 * W + W @ W / 6.0
    return np.eye(3) + (1 - math.cos(th)) / th**2 * W + (th - math.sin(th)) / th**3 * (W @ W)


def _make_aruco(cfg: TagDetectorConfig, dictionary_name: str, ids: list[int], window_px: int | None = None,
                thresh_constant: float | None = None):
    """An ArucoDetector for the given ids of the family (a sub-dictionary: reported ids are indices
    into ``ids``); ``window_px``: threshold with that one window instead of the config's range;
    ``thresh_constant``: instead of the config's adaptive_thresh_constant."""
    import cv2

    params = cv2.aruco.DetectorParameters()
    params.cornerRefinementMethod = getattr(cv2.aruco, _REFINEMENT[cfg.corner_refinement])
    params.cornerRefinementWinSize = cfg.corner_refinement_win_size_px
    params.relativeCornerRefinmentWinSize = cfg.relative_corner_refinement_win_size
    params.cornerRefinementMaxIterations = cfg.corner_refinement_max_iterations
    params.cornerRefinementMinAccuracy = cfg.corner_refinement_min_accuracy_px
    params.adaptiveThreshWinSizeMin = cfg.adaptive_thresh_win_size_min_px
    params.adaptiveThreshWinSizeMax = cfg.adaptive_thresh_win_size_max_px
    params.adaptiveThreshWinSizeStep = cfg.adaptive_thresh_win_size_step_px
    if window_px is not None:
        params.adaptiveThreshWinSizeMin = params.adaptiveThreshWinSizeMax = window_px
    params.adaptiveThreshConstant = cfg.adaptive_thresh_constant if thresh_constant is None else thresh_constant
    params.minMarkerPerimeterRate = cfg.min_marker_perimeter_rate
    params.errorCorrectionRate = cfg.error_correction_rate
    params.minDistanceToBorder = cfg.min_distance_to_border_px
    params.minMarkerDistanceRate = cfg.min_marker_distance_rate
    base = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, dictionary_name))
    dictionary = cv2.aruco.Dictionary(base.bytesList[list(ids)], base.markerSize, base.maxCorrectionBits)
    return cv2.aruco.ArucoDetector(dictionary, params)


class BundleDetector:
    """Detects the bundle in frames of one calibrated camera; stateful only in its counters and
    the previous frame's tags (``detector.track``: searched around where they were first)."""

    def __init__(self, bundle: BundleConfig, calib: CameraCalibration, cfg: PerceptionConfig | None = None):
        import cv2

        self.bundle = bundle
        self.calib = calib
        self.cfg = cfg or PerceptionConfig()
        self.pose_cfg: BundlePoseConfig = self.cfg.pose
        self._ids = set(bundle.ids)
        self._corners_N = {t.id: tag_corners_in_N(t) for t in bundle.tags}
        self._tags = {t.id: t for t in bundle.tags}
        parents = nested_parents(bundle)
        self._children: dict[int, list[int]] = collections.defaultdict(list)
        for c, p in parents.items():
            self._children[p].append(c)
        self._level_of: dict[int, int] = {}
        for t in bundle.tags:
            k, i = 0, t.id
            while i in parents:
                i, k = parents[i], k + 1
            self._level_of[t.id] = k
        depth = max(self._level_of.values()) + 1
        self._level_ids = [[i for i in bundle.ids if self._level_of[i] == k] for k in range(depth)]
        # one detector per nesting level, knowing only that level's ids: a nested tag is then never
        # identified in its parent's pass, so it cannot make OpenCV skip the parent (OpenCV 5.1
        # never identifies a candidate that contains an identified marker)
        self._aruco_levels = [_make_aruco(self.cfg.detector, bundle.aruco_dictionary, ids) for ids in self._level_ids]
        w = self.cfg.detector.first_pass_win_size_px
        c = self.cfg.detector.first_pass_thresh_constant
        self._aruco_first = (None if w is None else
                             [_make_aruco(self.cfg.detector, bundle.aruco_dictionary, ids, w, c) for ids in self._level_ids])

        def region_passes(ids: list[int]) -> list:
            """A region's detectors (with their parameters, set per region): the first pass's window
            and constant (when set), then every window."""
            first = [_make_aruco(self.cfg.detector, bundle.aruco_dictionary, ids, w, c)] if w is not None else []
            return [(a, a.getDetectorParameters()) for a in first + [_make_aruco(self.cfg.detector,
                                                                                  bundle.aruco_dictionary, ids)]]

        self._roi_passes = [region_passes(ids) for ids in self._level_ids]
        self._Kinv = np.linalg.inv(calib.K)
        self._lm_criteria = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, self.pose_cfg.lm_max_iterations, 1e-10)
        dc = self.cfg.detector
        self._edges = EdgeRefiner(calib, samples_per_side=dc.edge_samples_per_side,
                                  profile_half_cells=dc.edge_profile_half_cells, max_shift_cells=dc.edge_max_shift_cells,
                                  min_cell_px=dc.edge_min_cell_px, max_line_rms_cells=dc.edge_max_line_rms_cells)
        self.counters: collections.Counter[str] = collections.Counter()
        self._previous: dict[int, np.ndarray] = {}  # the last frame's tags (tracking, ``_track``)
        self._prev_frame: tuple[int, float] | None = None  # its (seq, stamp_s)
        self._frames_since_full = 0

    # ------------------------------------------------------------------ tags
    def detect_tags(self, gray: np.ndarray) -> dict[int, np.ndarray]:
        """Bundle tags in a mono8 image: id -> (4, 2) float64 corners (distorted px, TL TR BR BL)."""
        return self._detect_tags(gray)[0]

    def _track(self, gray: np.ndarray, stream: bool) -> tuple[dict[int, np.ndarray], int] | None:
        """The previous frame's tags of its top found level, looked for around where they were
        (``track``; only within a stream: the frame follows the previous one); (found, level) or
        None to search the whole frame."""
        dc = self.cfg.detector
        prev, self._frames_since_full = self._previous, self._frames_since_full + 1
        if not dc.track or not stream or not prev or self._frames_since_full >= dc.full_frame_every:
            return None
        k = min(self._level_of[i] for i in prev)
        found: dict[int, np.ndarray] = {}
        for i, c in prev.items():
            if self._level_of[i] != k:
                continue
            centre = c.mean(axis=0)
            side = tag_side_px(c)
            grow = 1.0 + 2.0 * QUIET_CELLS / CELLS + 2.0 * dc.track_margin_tags + 2.0 * dc.track_margin_px / max(side, 1.0)
            self._find_in_region(gray, i, c, centre + (c - centre) * grow, found, rescale=False)
        if not found:
            self.counters["track_lost"] += 1
            return None
        self.counters["tracked_frames"] += 1
        return found, k

    def _detect_tags(self, gray: np.ndarray, stream: bool = False) -> tuple[dict[int, np.ndarray], set[int]]:
        """(tags as ``detect_tags``, ids whose edge refinement failed).

        Top-down through the nesting levels: a full-frame pass looks for the top-level tags only
        (a dictionary of their ids), then each found tag's nested tags are looked for in a small
        region predicted from it; only when no top-level tag is found does a full-frame pass look
        for the next level (the outer tag clipped: its nested tags are large then; the innermost
        level at half resolution)."""
        import cv2

        depth = len(self._level_ids)
        tracked = self._track(gray, stream)
        if tracked is not None:
            found, start = tracked
        else:
            found, start = {}, depth
            self._frames_since_full = 0
        half = None
        for k in range(depth if tracked is None else 0):
            # a level whose tags hold nested tags is searched at full resolution: at half resolution
            # its nested tags are at the ambiguous few-pixel size that costs the host tag bits
            # (measured: the middle tag at ~40 px needed 4-5 corrected bits); a leaf level at half
            # resolution, each hit then detected again at full resolution around it
            leaf = not any(self._children.get(i) for i in self._level_ids[k])
            if k == 0 or not leaf:
                hits = self._detect_full_frame(k, gray, 1.0)
            else:
                if half is None:
                    half = cv2.resize(gray, (gray.shape[1] // 2, gray.shape[0] // 2), interpolation=cv2.INTER_AREA)
                scale = half.shape[1] / gray.shape[1]
                hits = self._detect_full_frame(k, half, scale)
                refound: dict[int, np.ndarray] = {}
                for i, cs in hits.items():
                    if len(cs) == 1:
                        c = cs[0]
                        quiet = c.mean(axis=0) + (c - c.mean(axis=0)) * (1.0 + 2.0 * QUIET_CELLS / CELLS)
                        self._find_in_region(gray, i, c, quiet, refound)
                hits = {i: ([refound[i]] if i in refound else cs) for i, cs in hits.items()}
            if k > 0:
                self.counters["deeper_level_passes"] += 1
            self._merge(found, hits)
            if found:
                start = k
                break
        for k in range(start + 1, depth):
            for parent in [i for i in found if self._level_of[i] == k - 1]:
                for child in self._children.get(parent, ()):
                    if child not in found:
                        self._find_nested(gray, parent, found[parent], child, found)
        unrefined: set[int] = set(found) if not self.cfg.detector.edge_refinement else set()
        if self.cfg.detector.edge_refinement and found:
            ids = list(found)
            refined, ok = self._edges.refine(gray, np.stack([found[i] for i in ids]))
            self.counters["edge_refinement_failed"] += int(np.count_nonzero(~ok))
            found = {i: refined[k] for k, i in enumerate(ids)}
            unrefined = {i for k, i in enumerate(ids) if not ok[k]}
        self._previous = dict(found)
        return found, unrefined

    def _detect_full_frame(self, level: int, image: np.ndarray, scale: float) -> dict[int, list[np.ndarray]]:
        """One level's tags in the whole (possibly half-resolution) frame: the one-window first pass
        (``first_pass_win_size_px``), then, when it finds none, every window."""
        if self._aruco_first is not None:
            hits = self._detect(self._aruco_first[level], self._level_ids[level], image, scale)
            if self._first_pass_found(hits):
                return hits
            self.counters["first_pass_missed" if not hits else "first_pass_small"] += 1
        return self._detect(self._aruco_levels[level], self._level_ids[level], image, scale)

    def _first_pass_found(self, hits: dict[int, list[np.ndarray]]) -> bool:
        """A first pass's hits count only when there are some and every side of each spans
        ``first_pass_min_cell_px`` per cell."""
        min_side_px = CELLS * self.cfg.detector.first_pass_min_cell_px
        return bool(hits) and all(_side_lengths_px(c).min() >= min_side_px for cs in hits.values() for c in cs)

    def _detect(self, aruco, ids_of_level: list[int], image: np.ndarray, scale: float) -> dict[int, list[np.ndarray]]:
        """Run one detector; real id -> list of corner sets (full-image px, pixel centres kept)."""
        corners, ids, _ = aruco.detectMarkers(image)
        out: dict[int, list[np.ndarray]] = collections.defaultdict(list)
        if ids is not None:
            for c, i in zip(corners, ids.ravel()):
                c = c.reshape(4, 2).astype(np.float64)
                if scale != 1.0:
                    c = (c + 0.5) / scale - 0.5
                out[ids_of_level[int(i)]].append(c)
        return out

    def _merge(self, found: dict[int, np.ndarray], hits: dict[int, list[np.ndarray]], offset=(0.0, 0.0)) -> None:
        for i, cs in hits.items():
            if len(cs) > 1:  # the same id twice: which one is the bundle's is unknowable
                self.counters["duplicate_tags"] += 1
                continue
            found[i] = cs[0] + np.asarray(offset)

    def _find_nested(self, gray: np.ndarray, parent: int, parent_px: np.ndarray, child: int,
                     found: dict[int, np.ndarray]) -> None:
        """Look for ``child`` where its parent's corners put it (a homography from the parent: an
        interpolation, accurate), in a region scaled so the child spans ``nested_roi_side_px``."""
        import cv2

        ratio = self._tags[child].side_m / self._tags[parent].side_m
        if 1.2 * ratio * tag_side_px(parent_px) < self.cfg.detector.nested_min_side_px:
            return  # clearly too small (perspective changes sizes within a tag by less than 20 %)
        H = cv2.getPerspectiveTransform(self._corners_N[parent][:, :2].astype(np.float32),
                                        self.calib.undistort_px(parent_px).astype(np.float32))
        ctag = self._tags[child]
        q = ctag.side_m / 2 + QUIET_CELLS * ctag.cell_m
        cx, cy = ctag.center_in_N_m
        pts_N = np.vstack([self._corners_N[child][:, :2],
                           [[cx - q, cy + q], [cx + q, cy + q], [cx + q, cy - q], [cx - q, cy - q]]])
        pin = cv2.perspectiveTransform(pts_N.reshape(-1, 1, 2), H).reshape(-1, 2)
        px = self.calib.project_px(np.column_stack([pin, np.ones(len(pin))]) @ self._Kinv.T)
        if tag_side_px(px[:4]) < self.cfg.detector.nested_min_side_px:
            return  # too small to be of use: stays out of the pose anyway
        self.counters["nested_passes"] += 1
        self._find_in_region(gray, child, px[:4], px[4:], found)

    def _find_in_region(self, gray: np.ndarray, tag_id: int, corners_px: np.ndarray, quiet_px: np.ndarray,
                        found: dict[int, np.ndarray], rescale: bool = True) -> bool:
        """Detect ``tag_id`` in the region around its expected corners (``corners_px``, quiet-zone
        corners ``quiet_px``; distorted px), scaled so the tag spans ``nested_roi_side_px`` (unless
        ``rescale`` is False: full resolution, for tracking, where the first pass's window and
        constant are tried first), with a detector that takes only candidates of about that size
        (in a small image the full-frame perimeter floor would let every data cell around in as a
        candidate: ~1 ms instead of ~0.2)."""
        import cv2

        dc = self.cfg.detector
        h, w = gray.shape
        side_px = tag_side_px(corners_px)
        m = dc.min_distance_to_border_px
        if np.any(corners_px < m) or np.any(corners_px[:, 0] > w - 1 - m) or np.any(corners_px[:, 1] > h - 1 - m):
            return False  # (predicted) clipped by the image border
        pad = 4.0 + 0.2 * side_px
        u0, v0 = np.maximum(np.floor(quiet_px.min(axis=0) - pad).astype(int), 0)
        u1, v1 = np.minimum(np.ceil(quiet_px.max(axis=0) + pad).astype(int) + 1, [w, h])
        roi = gray[v0:v1, u0:u1]
        scale = dc.nested_roi_side_px / max(side_px, 1.0) if rescale else 1.0
        if abs(scale - 1.0) > 0.05:
            roi = cv2.resize(roi, None, fx=scale, fy=scale, interpolation=cv2.INTER_AREA if scale < 1.0 else cv2.INTER_LINEAR)
        else:
            scale = 1.0
        k = self._level_of[tag_id]
        passes = self._roi_passes[k] if not rescale else self._roi_passes[k][-1:]
        for j, (aruco, params) in enumerate(passes):
            params.minMarkerPerimeterRate = 0.5 * 4 * scale * side_px / max(roi.shape)
            aruco.setDetectorParameters(params)
            hits = self._detect(aruco, self._level_ids[k], roi, scale)
            if tag_id in hits and (j == len(passes) - 1 or self._first_pass_found({tag_id: hits[tag_id]})):
                self._merge(found, {tag_id: hits[tag_id]}, (u0, v0))
                return True
        return False

    # ------------------------------------------------------------------ pose
    def estimate_pose(self, tags: dict[int, np.ndarray], stamp_s: float = 0.0, seq: int = 0,
                      unrefined: set[int] | frozenset[int] = frozenset()) -> tuple[BundlePose | None, str]:
        """(pose, '') from detected tag corners (id -> (4, 2) distorted px), or (None, reason).
        unrefined: tags whose corners were not edge-refined (noisier: ``unrefined_corner_sigma_px``).

        A fit whose reprojection error is above the threshold is repeated without the unrefined tags
        when refined ones remain (counted as 'unrefined_dropped'), and that pose kept when it fits
        within ``refined_refit_max_error_px``: an outline the edge fit could not confirm (clipped,
        or merged with its surroundings) does not cost the pose that the refined tags agree on."""
        cfg = self.pose_cfg
        ids = [i for i in sorted(tags) if tag_side_px(tags[i]) >= cfg.min_tag_side_px]
        if not ids:
            return None, "too_small"
        pose, reason = self._fit(tags, ids, stamp_s, seq, unrefined)
        refined = [i for i in ids if i not in unrefined]
        if reason == "reprojection" and refined and len(refined) < len(ids) and 4 * len(refined) >= cfg.min_corners:
            self.counters["unrefined_dropped"] += 1
            refit, why = self._fit(tags, refined, stamp_s, seq, frozenset())
            if refit is not None and refit.reprojection_error_px <= cfg.refined_refit_max_error_px:
                return refit, why
        return pose, reason

    def _fit(self, tags: dict[int, np.ndarray], ids: list[int], stamp_s: float, seq: int,
             unrefined: set[int] | frozenset[int]) -> tuple[BundlePose | None, str]:
        """One PnP over the corners of ``ids``: (pose, '') or (None, reason)."""
        import cv2

        cfg = self.pose_cfg
        n = 4 * len(ids)
        if n < cfg.min_corners:
            return None, "too_few_corners"
        obj = np.vstack([self._corners_N[i] for i in ids])
        img = np.vstack([tags[i] for i in ids])
        norm = self.calib.undistort_normalized(img)
        try:
            ok, rvec, tvec = cv2.solvePnP(obj, norm.reshape(-1, 1, 2), np.eye(3), None, flags=cv2.SOLVEPNP_SQPNP)
            if not ok:
                return None, "pnp_failed"
            rvec, tvec = cv2.solvePnPRefineLM(obj, img.reshape(-1, 1, 2), self.calib.K, self.calib.dist,
                                              rvec, tvec, self._lm_criteria)
        except cv2.error:
            return None, "pnp_failed"
        rvec, tvec = rvec.reshape(3), tvec.reshape(3)
        if not (np.all(np.isfinite(rvec)) and np.all(np.isfinite(tvec))):
            return None, "pnp_failed"
        R_C_N = cv2.Rodrigues(rvec)[0]
        pts_C = obj @ R_C_N.T + tvec
        if np.any(pts_C[:, 2] <= 0.0):
            return None, "behind_camera"
        if float(R_C_N[:, 2] @ tvec) >= 0.0:  # N's +z must point back toward the camera
            return None, "facing_away"
        rng = float(np.linalg.norm(tvec))
        if not cfg.range_min_m <= rng <= cfg.range_max_m:
            return None, "range"
        proj, jac = cv2.projectPoints(obj, rvec, tvec, self.calib.K, self.calib.dist)
        resid = (img - proj.reshape(-1, 2)).ravel()
        rms = float(np.sqrt(np.mean(np.sum(resid.reshape(-1, 2) ** 2, axis=1))))
        if rms > cfg.max_reprojection_error_px:
            return None, "reprojection"
        J = jac[:, :6]
        dof = 2 * n - 6
        sigma = cfg.corner_sigma_px
        if cfg.corner_sigma_from_residual and dof >= cfg.min_dof_for_residual_sigma:
            sigma = max(sigma, math.sqrt(float(resid @ resid) / dof))
        # per-residual sigma: unrefined tags' corners are noisier; the fit is unweighted, so its
        # covariance is the sandwich (J^T J)^-1 J^T S J (J^T J)^-1 (= sigma^2 (J^T J)^-1 when equal)
        s2 = np.repeat([max(sigma, cfg.unrefined_corner_sigma_px) ** 2 if i in unrefined else sigma**2
                        for i in ids], 8)
        info = J.T @ J
        w, V = np.linalg.eigh(info)
        if not (np.all(np.isfinite(w)) and w[0] > 1e-14 * w[-1] > 0.0):
            return None, "degenerate"
        info_inv = (V / w) @ V.T
        cov_theta = info_inv @ (J.T @ (s2[:, None] * J)) @ info_inv
        T = np.eye(6)
        T[:3, :3] = so3_left_jacobian(rvec)
        cov = T @ cov_theta @ T.T
        cov = 0.5 * (cov + cov.T)
        if not np.all(np.isfinite(cov)):
            return None, "degenerate"
        uv = (self.calib.fx_px * tvec[0] / tvec[2], self.calib.fy_px * tvec[1] / tvec[2])
        return BundlePose(stamp_s=stamp_s, R_C_N=R_C_N, p_N_in_C=tvec.copy(), cov=cov, uv_px=(float(uv[0]), float(uv[1])),
                          tag_ids=tuple(ids), n_corners=n, reprojection_error_px=rms, seq=seq), ""

    # ------------------------------------------------------------------ frame
    def detect(self, frame: CameraFrame) -> Detection:
        """The bundle in one frame (never raises on a bad frame: reason 'bad_frame', counted)."""
        t0 = time.perf_counter()
        self.counters["frames"] += 1
        problem = frame_problem(frame.image, self.calib.width_px, self.calib.height_px)
        if problem:
            self.counters["bad_frame"] += 1
            self._previous = {}
            return Detection(frame.stamp_s, None, {}, "bad_frame", (time.perf_counter() - t0) * 1e3, frame.seq)
        prev, self._prev_frame = self._prev_frame, (frame.seq, frame.stamp_s)
        stream = prev is not None and frame.seq == prev[0] + 1 and 0.0 < frame.stamp_s - prev[1] <= \
            self.cfg.detector.track_max_gap_s
        tags, unrefined = self._detect_tags(to_gray(frame.image), stream)
        if not tags:
            pose, reason = None, "no_tags"
        else:
            pose, reason = self.estimate_pose(tags, frame.stamp_s, frame.seq, unrefined)
        if pose is None:
            self.counters[reason] += 1
        else:
            self.counters["poses"] += 1
        return Detection(frame.stamp_s, pose, tags, reason, (time.perf_counter() - t0) * 1e3, frame.seq)

    def detect_image(self, image: np.ndarray, stamp_s: float = 0.0, seq: int = 0) -> Detection:
        return self.detect(CameraFrame(stamp_s=stamp_s, image=image, seq=seq))
