"""What the relative-state estimator outputs each cycle.

Frames and layout as ``common.model``: x (13,) = [p_B_in_N (m), v_B_in_N (m/s), q_N_B (wxyz),
u_I, v_I (px from the principal point), gimbal_angle (rad)]. Error state of the covariance:
``uav_agent.estimation.functions`` (dp, dv in N; dphi the N-frame attitude error; dtheta; and,
with the acceleration bias, db in N, m/s^2).
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass

import numpy as np

from uav_agent.estimation.functions import IE_P, IE_PHI


class EstimatorStatus(enum.Enum):
    """INITIALISING: no tag pose accepted yet (x is a placeholder); NOMINAL: a tag pose accepted
    within ``dead_reckoning_after_s``; DEAD_RECKONING: predicting without the tags for longer;
    RESET: the filter diverged and reset itself, x holds the last estimate until the next tag pose
    re-initialises it (``reset_reason`` says why)."""

    INITIALISING = "initialising"
    NOMINAL = "nominal"
    DEAD_RECKONING = "dead_reckoning"
    RESET = "reset"


@dataclass(frozen=True)
class EstimatorCounters:
    """Measurements by channel and outcome since construction (or ``reset()``).

    accepted / gated (Mahalanobis) / invalid (malformed: NaN, non-orthonormal, non-PD covariance,
    target behind the camera); too_old: stamped before the history (rejected); future: stamped
    further ahead than ``max_future_s`` (rejected); uv_fallback: gated poses whose bundle-centre
    (u_I, v_I) was fused instead; replayed_nodes: history nodes re-propagated after delayed
    measurements; resets: divergence resets (non-finite, covariance bound, persistent gating,
    predict gap); invalid_inputs: predicts with non-finite or mis-shaped inputs (the last valid
    ones were held)."""

    tag_accepted: int = 0
    tag_gated: int = 0
    tag_invalid: int = 0
    uv_fallback: int = 0
    attitude_accepted: int = 0
    attitude_gated: int = 0
    attitude_invalid: int = 0
    gimbal_accepted: int = 0
    gimbal_gated: int = 0
    gimbal_invalid: int = 0
    too_old: int = 0
    future: int = 0
    invalid_inputs: int = 0
    replayed_nodes: int = 0
    resets: int = 0


@dataclass(frozen=True)
class RelativeEstimate:
    """The estimator's output at ``stamp_s`` (the last predict time, the caller's clock).

    x (13,): the state, (u_I, v_I) the projection of the estimated pose
    (``common.model.consistent_image_state``; held at the last finite values if the target is
    behind the camera). P (n, n): error-state covariance, n = 10 (13 with the acceleration bias).
    accel_bias_N (3,) m/s^2 (zeros without the bias state). time_since_seen_s: since the capture
    time of the last accepted tag pose (inf before the first). target_visible: the latest tag pose
    was accepted and is at most ``visible_timeout_s`` old. Arrays are read-only.
    """

    stamp_s: float
    x: np.ndarray
    P: np.ndarray
    accel_bias_N: np.ndarray
    status: EstimatorStatus
    time_since_seen_s: float
    target_visible: bool
    counters: EstimatorCounters
    reset_reason: str = ""

    @property
    def valid(self) -> bool:
        """Whether x is an estimate a controller may use (NOMINAL or DEAD_RECKONING)."""
        return self.status in (EstimatorStatus.NOMINAL, EstimatorStatus.DEAD_RECKONING)

    @property
    def position_sigma_m(self) -> np.ndarray:
        """Per-axis 1-sigma of p_B_in_N (3,), m."""
        return np.sqrt(np.clip(np.diag(self.P)[IE_P], 0.0, None))

    @property
    def attitude_sigma_rad(self) -> np.ndarray:
        """Per-axis 1-sigma of the N-frame attitude error (3,), rad (z: relative yaw)."""
        return np.sqrt(np.clip(np.diag(self.P)[IE_PHI], 0.0, None))

    @property
    def seen(self) -> bool:
        return math.isfinite(self.time_since_seen_s)
