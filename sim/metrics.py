"""Why a trial ended, and what it scored (the paper's "Comparison Experiments").

Per trial, from the truth series (one sample per controller period):

- tracking RMSE (m): sqrt(mean ||p_B_in_N - p_ref||^2) over all samples (the paper keeps
  Out-of-FOV trials in the RMSE; excluding Out-of-Range trials is the experiment's business);
- visibility rate (0-1): fraction of samples with the target visible (truth, no noise or delay);
- mean / std / median pixel distance sqrt(u_I^2 + v_I^2) of the target from the image centre over
  the visible samples (NaN if none);
- max UAV speed (m/s) and acceleration (m/s^2, dv/dt in W) against the 12 m/s / 3 m/s^2 envelope;
- outcome: OUT_OF_RANGE if the trial ended because the horizontal UAV-UGV distance exceeded
  the limit (5 m); else OUT_OF_FOV if the target left the image at least once while in range;
  else SUCCESS. A trial that ended for another reason (non-finite state, crash, controller
  exception) is FAILED.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from enum import Enum

import numpy as np


class TrialExit(str, Enum):
    """Why run_trial stopped."""

    COMPLETED = "completed"  # reached the scenario's duration
    OUT_OF_RANGE = "out_of_range"  # horizontal UAV-UGV distance above the limit
    NONFINITE = "nonfinite"  # a plant state became NaN/inf (diverged)
    CRASHED = "crashed"  # the UAV went below the minimum world height
    CONTROLLER_ERROR = "controller_error"  # the controller raised


class Outcome(str, Enum):
    SUCCESS = "success"
    OUT_OF_FOV = "out_of_fov"
    OUT_OF_RANGE = "out_of_range"
    FAILED = "failed"  # ended by NONFINITE, CRASHED or CONTROLLER_ERROR


@dataclass(frozen=True)
class TrialMetrics:
    outcome: Outcome
    exit_status: TrialExit
    duration_s: float
    n_samples: int
    rmse_m: float
    visibility_rate: float
    mean_image_distance_px: float
    std_image_distance_px: float
    median_image_distance_px: float
    max_speed_m_s: float
    max_accel_m_s2: float
    max_horizontal_distance_m: float

    def as_dict(self) -> dict:
        d = asdict(self)
        d["outcome"] = self.outcome.value
        d["exit_status"] = self.exit_status.value
        return d


def body_pitch_rad(q_wxyz: np.ndarray) -> np.ndarray:
    """ZYX-Euler pitch (rad) of (K, 4) scalar-first quaternions of B (FLU): positive with x_B below
    the horizon (nose down). The same for q_N_B and q_W_B, since N and W differ by a yaw."""
    q = np.asarray(q_wxyz, dtype=float).reshape(-1, 4)
    w, x, y, z = q.T
    return np.arcsin(np.clip(2.0 * (w * y - z * x), -1.0, 1.0))


def tracking_rmse(p_B_in_N: np.ndarray, p_ref: np.ndarray) -> float:
    """sqrt(mean_k ||p_B_in_N_k - p_ref_k||^2) in m; p_B_in_N, p_ref (K, 3)."""
    p_B_in_N, p_ref = np.asarray(p_B_in_N, dtype=float), np.asarray(p_ref, dtype=float)
    if p_B_in_N.shape != p_ref.shape or p_B_in_N.ndim != 2 or p_B_in_N.shape[1] != 3:
        raise ValueError(f"p_B_in_N and p_ref must both be (K, 3), got {p_B_in_N.shape} and {p_ref.shape}")
    if p_B_in_N.shape[0] == 0:
        return math.nan
    return float(np.sqrt(np.mean(np.sum((p_B_in_N - p_ref) ** 2, axis=1))))


def image_distances(u_I: np.ndarray, v_I: np.ndarray, visible: np.ndarray) -> np.ndarray:
    """Pixel distances from the image centre of the visible samples (px)."""
    vis = np.asarray(visible, dtype=bool)
    return np.hypot(np.asarray(u_I, dtype=float)[vis], np.asarray(v_I, dtype=float)[vis])


def outcome_of(exit_status: TrialExit, visible: np.ndarray) -> Outcome:
    """The outcome rules of the module docstring."""
    if exit_status is TrialExit.OUT_OF_RANGE:
        return Outcome.OUT_OF_RANGE
    if exit_status is not TrialExit.COMPLETED:
        return Outcome.FAILED
    if not np.all(np.asarray(visible, dtype=bool)):
        return Outcome.OUT_OF_FOV
    return Outcome.SUCCESS


def compute_metrics(
    t_s: np.ndarray,
    p_B_in_N: np.ndarray,
    p_ref: np.ndarray,
    u_I: np.ndarray,
    v_I: np.ndarray,
    visible: np.ndarray,
    exit_status: TrialExit,
    speed_m_s: np.ndarray | None = None,
    accel_m_s2: np.ndarray | None = None,
    horizontal_distance_m: np.ndarray | None = None,
) -> TrialMetrics:
    """Metrics of one trial from its series (K samples; p_* (K, 3); the rest (K,)).

    ``visible`` is the truth visibility; for an OUT_OF_RANGE trial the last sample is the one out
    of range and its visibility does not count toward Out-of-FOV (the outcome is Out-of-Range).
    """
    t_s = np.asarray(t_s, dtype=float)
    vis = np.asarray(visible, dtype=bool)
    if vis.shape[0] != t_s.shape[0]:
        raise ValueError("visible and t_s must have the same length")
    d = image_distances(u_I, v_I, vis)
    has = d.size > 0

    def _max(a):
        return float(np.max(a)) if a is not None and len(a) else math.nan

    return TrialMetrics(
        outcome=outcome_of(exit_status, vis),
        exit_status=exit_status,
        duration_s=float(t_s[-1] - t_s[0]) if t_s.size else 0.0,
        n_samples=int(t_s.size),
        rmse_m=tracking_rmse(p_B_in_N, p_ref),
        visibility_rate=float(np.mean(vis)) if vis.size else math.nan,
        mean_image_distance_px=float(np.mean(d)) if has else math.nan,
        std_image_distance_px=float(np.std(d)) if has else math.nan,
        median_image_distance_px=float(np.median(d)) if has else math.nan,
        max_speed_m_s=_max(speed_m_s),
        max_accel_m_s2=_max(accel_m_s2),
        max_horizontal_distance_m=_max(horizontal_distance_m),
    )
