"""Perception configuration (``configs/perception.yaml``): tag detector, bundle-pose estimation,
and which calibration and bundle files they use. Units in the field names; pixels are ``_px``."""

from __future__ import annotations

from pathlib import Path
from typing import Literal

from pydantic import Field, field_validator, model_validator

from common.config import ConfigError, StrictModel, load_config


class TagDetectorConfig(StrictModel):
    """``cv2.aruco.ArucoDetector`` parameters (the names map to ``cv2.aruco.DetectorParameters``).

    corner_refinement: 'subpix' (cornerSubPix on each corner, ~0.1 ms per frame), 'contour' (line
    fits along the contour), 'apriltag' (AprilTag's quad fitting: ~10x slower; measured in
    uav_agent/perception/README.md) or 'none' (integer contour corners, biased by half a pixel).
    """

    corner_refinement: Literal["none", "subpix", "contour", "apriltag"] = "subpix"
    corner_refinement_win_size_px: int = Field(5, ge=1, le=25, description="largest half window of cornerSubPix")
    relative_corner_refinement_win_size: float = Field(
        0.3, gt=0.0, le=1.0, allow_inf_nan=False,
        description="cornerSubPix half window as a fraction of a tag cell (capped by the field above)")
    corner_refinement_max_iterations: int = Field(30, ge=1, le=1000)
    corner_refinement_min_accuracy_px: float = Field(0.01, gt=0.0, le=1.0, allow_inf_nan=False)
    adaptive_thresh_win_size_min_px: int = Field(3, ge=3, le=101)
    adaptive_thresh_win_size_max_px: int = Field(23, ge=3, le=201)
    adaptive_thresh_win_size_step_px: int = Field(10, ge=1, le=100)
    adaptive_thresh_constant: float = Field(7.0, ge=0.0, le=255.0, allow_inf_nan=False)
    min_marker_perimeter_rate: float = Field(
        0.03, gt=0.0, le=4.0, allow_inf_nan=False,
        description="smallest tag perimeter as a fraction of the image's larger side (0.03: 19 px at 640)")
    error_correction_rate: float = Field(
        0.6, ge=0.0, le=1.0, allow_inf_nan=False,
        description="fraction of the family's correctable bits that may be corrected (0.6: 3 of 5 for 36h11)")
    min_distance_to_border_px: int = Field(3, ge=0, le=100)
    edge_refinement: bool = Field(
        True, description="re-locate each corner from its tag's four fitted edges (uav_agent/perception/edges.py)")
    edge_samples_per_side: int = Field(16, ge=3, le=200, description="edge profiles per tag side")
    edge_profile_half_cells: float = Field(
        0.5, gt=0.0, le=1.0, allow_inf_nan=False,
        description="profile reach to either side of an edge, in tag cells (< 1: border and quiet zone only)")
    edge_max_shift_cells: float = Field(
        0.6, gt=0.0, le=2.0, allow_inf_nan=False,
        description="largest corner move of the edge refinement (cells); more keeps the detector's corners")
    edge_min_cell_px: float = Field(
        1.6, gt=0.0, le=100.0, allow_inf_nan=False,
        description="tags whose cells are narrower than this across an edge (px, mean along it) keep the "
                    "detector's corners (measured: fits 0.7 px off at 1.4 px, 0.05-0.2 px at >= 1.9 px)")
    edge_max_line_rms_cells: float = Field(
        0.045, gt=0.0, le=10.0, allow_inf_nan=False,
        description="a side whose edge points scatter about their fitted line by more than this (RMS, in "
                    "cells across the edge) makes the tag keep the detector's corners: on the rendered grid "
                    "clean edges scatter 0.003-0.035 cells; the one fit above (0.054, ~2 px cells at 5 m and "
                    "60 deg) had corners 0.36 px off, where the pose's covariance assumes ~0.1")
    nested_min_side_px: float = Field(
        16.0, ge=4.0, le=10000.0, allow_inf_nan=False,
        description="a nested tag is looked for only when its parent predicts it at least this large (px)")
    nested_roi_side_px: float = Field(
        80.0, ge=16.0, le=1000.0, allow_inf_nan=False,
        description="the region searched for a nested tag is scaled so the tag spans this (px)")
    min_marker_distance_rate: float = Field(
        0.05, gt=0.0, le=1.0, allow_inf_nan=False,
        description="OpenCV's minMarkerDistanceRate: candidates closer than this fraction of their perimeter are "
                    "merged (OpenCV's 0.125 merged the outer tag with its white sheet's outline on a dark deck)")
    track: bool = Field(
        True, description="look for the previous frame's tags around where they were first (a small region "
                          "instead of the whole frame: the full-frame candidate search on a textured ground is "
                          "most of the cost); the whole frame when that fails and every full_frame_every frames")
    track_margin_tags: float = Field(
        0.5, ge=0.0, le=10.0, allow_inf_nan=False,
        description="the tracked region reaches this many tag sides beyond the previous quiet zone (motion)")
    track_margin_px: float = Field(24.0, ge=0.0, le=1000.0, allow_inf_nan=False,
                                   description="... plus this many pixels")
    track_max_gap_s: float = Field(0.2, gt=0.0, le=10.0, allow_inf_nan=False,
                                   description="a frame continues the stream (is tracked) within this of the last")
    full_frame_every: int = Field(
        15, ge=1, le=10000, description="a full-frame search at least every this many frames (other tags, "
                                        "another level taking over): 0.5 s at 30 Hz")
    first_pass_win_size_px: int | None = Field(
        7, ge=3, le=101, description="a full-frame search thresholds with this one window first (px, odd) and "
                                     "runs every window of adaptive_thresh_win_size_* only when that finds no tag "
                                     "of the level; None: every window at once. Each window is a threshold and "
                                     "contour pass over the whole frame: on the rendered accuracy grid 7 px alone "
                                     "finds a pose in 136 of 143 views, misses none that meets the accuracy "
                                     "targets, and takes 2.5 instead of 5.8 ms (p50, one core)")
    first_pass_min_cell_px: float = Field(
        3.0, ge=0.0, le=100.0, allow_inf_nan=False,
        description="... and only a tag whose narrowest side spans this many px per cell (8 cells) counts as "
                    "found by it: on smaller or steeply foreshortened tags one window gave corners the edge "
                    "fit accepted with a covariance 4x too small (60 deg tilt at 4-5 m, NEES 93)")

    first_pass_thresh_constant: float | None = Field(
        10.0, ge=0.0, le=255.0, allow_inf_nan=False,
        description="the first pass's adaptive-threshold constant (grey levels below the window mean; "
                    "None: adaptive_thresh_constant): a print's black border is far darker than its "
                    "surroundings, while a textured ground's faint blobs give most of the contours the "
                    "pass must trace at a low constant (rendered bench frame: 1.2 ms at 7, 0.45 at 10); a "
                    "miss falls back to every window at adaptive_thresh_constant. A tracked region is "
                    "searched the same way (stream p50 1.5 -> 1.0 ms)")

    @field_validator("first_pass_win_size_px")
    @classmethod
    def _odd_window(cls, v: int | None) -> int | None:
        if v is not None and v % 2 == 0:
            raise ValueError(f"first_pass_win_size_px must be odd, got {v}")
        return v

    @model_validator(mode="after")
    def _window_order(self) -> "TagDetectorConfig":
        if self.adaptive_thresh_win_size_max_px < self.adaptive_thresh_win_size_min_px:
            raise ValueError("adaptive_thresh_win_size_max_px < adaptive_thresh_win_size_min_px")
        return self


class BundlePoseConfig(StrictModel):
    """One PnP over all visible bundle corners and the checks a pose must pass."""

    min_corners: int = Field(4, ge=4, le=400, description="fewest corners for a pose (4 per tag)")
    min_tag_side_px: float = Field(
        16.0, ge=0.0, le=10000.0, allow_inf_nan=False,
        description="tags whose mean side is shorter (px) stay out of the PnP: at 2 px per cell their "
                    "corners are off by ~1 px, several times the error of a larger tag's")
    max_reprojection_error_px: float = Field(2.0, gt=0.0, le=100.0, allow_inf_nan=False,
                                             description="largest RMS reprojection error of an accepted pose")
    refined_refit_max_error_px: float = Field(
        0.5, gt=0.0, le=100.0, allow_inf_nan=False,
        description="a fit over all tags above max_reprojection_error_px is repeated over the edge-refined "
                    "tags alone, and that pose accepted only when its RMS error is below this (px): refined "
                    "corners are good to ~0.1 px, and a single tag's 4 corners leave the fit 2 degrees of "
                    "freedom, so a loose bound would pass a misplaced corner (7 px off: 1.4 px RMS)")
    range_min_m: float = Field(0.1, gt=0.0, le=1000.0, allow_inf_nan=False, description="nearest plausible |p_N_in_C|")
    range_max_m: float = Field(15.0, gt=0.0, le=1000.0, allow_inf_nan=False, description="farthest plausible |p_N_in_C|")
    corner_sigma_px: float = Field(
        0.1, gt=0.0, le=20.0, allow_inf_nan=False,
        description="corner noise (1 sigma, px, per axis) for the covariance; a floor when estimated "
                    "(edge-fitted corners on synthetic views: 0.02-0.08 px)")
    unrefined_corner_sigma_px: float = Field(
        1.0, gt=0.0, le=20.0, allow_inf_nan=False,
        description="corner noise of a tag whose edges were not fitted (cells < 1.6 px: cornerSubPix corners "
                    "measured up to ~1.8 px off)")
    corner_sigma_from_residual: bool = Field(
        True, description="sigma = max(corner_sigma_px, residual RMS scaled to its dof) when the dof allow")
    min_dof_for_residual_sigma: int = Field(
        4, ge=1, le=1000, description="residual degrees of freedom (2 n - 6) needed to estimate sigma")
    lm_max_iterations: int = Field(20, ge=1, le=1000, description="Levenberg-Marquardt iterations (solvePnPRefineLM)")

    @model_validator(mode="after")
    def _range_order(self) -> "BundlePoseConfig":
        if self.range_max_m <= self.range_min_m:
            raise ValueError("range_max_m must be greater than range_min_m")
        return self


class PerceptionConfig(StrictModel):
    """``configs/perception.yaml``: files (relative to ``configs/`` or as given) and parameters."""

    calibration: str = Field("calibration/sim_camera.yaml", description="cv2.FileStorage calibration file")
    bundle: str = Field("bundle.yaml", description="bundle layout")
    detector: TagDetectorConfig = TagDetectorConfig()
    pose: BundlePoseConfig = BundlePoseConfig()


DEFAULT_PERCEPTION = "perception.yaml"


def load_perception_config(path: str | Path = DEFAULT_PERCEPTION) -> PerceptionConfig:
    """Load ``configs/perception.yaml`` (or a path); ConfigError (one line) when invalid."""
    try:
        return load_config(path, PerceptionConfig)
    except ConfigError as err:
        raise ConfigError("; ".join(line.strip() for line in str(err).splitlines())) from None
