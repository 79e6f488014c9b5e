"""Measurement types of the perception chain, shared by perception, estimation and the pipeline.

Frames: C camera (OpenCV: x right, y down, z along the optical axis), N the UGV / bundle frame
(z up, the bundle in N's plane z = 0, centred on N's origin). Times are seconds on the clock of
the pipeline that consumes them (simulated time in-process, wall clock ``time.time()`` on the
robot); ``stamp_s`` is always the capture (mid-exposure) time, never the arrival time.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass(frozen=True)
class CameraFrame:
    """One image. image: (H, W) uint8 (mono8) or (H, W, 3) uint8 (bgr8); stamp_s: capture time
    (s); seq: the source's frame counter (rises by one per frame, gaps mean dropped frames)."""

    stamp_s: float
    image: np.ndarray
    seq: int = 0
    source: str = ""


@dataclass(frozen=True)
class BundlePose:
    """The bundle's pose in the camera from one frame (one PnP over every visible tag's corners).

    R_C_N (3, 3): maps N-coordinates to C-coordinates; p_N_in_C (3,): N's origin in C (m).
    cov (6, 6): covariance of the error [dphi (3, rad), dp (3, m)], both in C, defined by
    R_C_N_true = Exp(dphi) @ R_C_N and p_N_in_C_true = p_N_in_C + dp (left perturbation).
    uv_px: N's origin projected with the undistorted pinhole (fx x/z, fy y/z), measured from the
    principal point (u right, v down) — the model's (u_I, v_I).
    tag_ids: the tags used; n_corners: corners in the PnP (4 per tag);
    reprojection_error_px: RMS reprojection error of those corners (distorted image, px).
    """

    stamp_s: float
    R_C_N: np.ndarray
    p_N_in_C: np.ndarray
    cov: np.ndarray
    uv_px: tuple[float, float]
    tag_ids: tuple[int, ...]
    n_corners: int
    reprojection_error_px: float
    seq: int = 0


@dataclass(frozen=True)
class Detection:
    """What one frame gave: ``pose`` (None when the bundle was not found or the pose was
    rejected), the raw tag corners for telemetry (id -> (4, 2) px, TL TR BR BL, distorted image),
    why a pose is missing (``reason``: '' when there is one) and the detector's wall time (ms)."""

    stamp_s: float
    pose: BundlePose | None
    corners_px: dict[int, np.ndarray] = field(default_factory=dict)
    reason: str = ""
    detect_ms: float = 0.0
    seq: int = 0
