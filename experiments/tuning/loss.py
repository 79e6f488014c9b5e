"""The paper's composite tuning loss (Comparison Experiments):

    loss = RMSE + w_uv * mean_image_distance / d_norm + w_fov * fov_exit_fraction + w_fail * failed

with w_uv = 5, d_norm = 320 px, w_fov = 1, w_fail = 50, per scenario, averaged over the study's
scenarios. Per scenario (a trial row of ``experiments.trial.run_job``):

- RMSE (m): the trial's tracking RMSE over the samples flown. An Out-of-Range or failed trial
  keeps the RMSE of the part it flew (its failure term, 50, dominates any RMSE); a non-finite RMSE
  (nothing flown) counts as ``RMSE_FALLBACK_M``.
- mean_image_distance (px): mean distance of the target from the image centre over the visible
  frames; a trial that never saw the target counts the image's half-diagonal (the farthest a
  visible target can be).
- fov_exit_fraction = 1 - visibility_rate: the fraction of the flown frames without the target in
  the image.
- failed (0/1): the paper's tracking failure: the trial ended Out-of-Range (horizontal distance
  above 5 m) or failed (crash, non-finite state, controller error). Out-of-FOV is not a failure
  here: it is what fov_exit_fraction measures.
"""

from __future__ import annotations

import math

W_UV = 5.0
D_NORM_PX = 320.0
W_FOV = 1.0
W_FAIL = 50.0
RMSE_FALLBACK_M = 5.0  # the Out-of-Range distance: the worst a flown trial can track
FAILED_OUTCOMES = ("out_of_range", "failed")
TERMS = ("rmse_m", "mean_image_distance_px", "fov_exit_fraction", "failed")


def _finite(v) -> bool:
    return isinstance(v, (int, float)) and math.isfinite(v)


def scenario_terms(row: dict, never_visible_px: float) -> dict:
    """The loss terms of one trial row (module docstring)."""
    rmse = row.get("rmse_m")
    px = row.get("mean_image_distance_px")
    vis = row.get("visibility_rate")
    return {
        "rmse_m": float(rmse) if _finite(rmse) else RMSE_FALLBACK_M,
        "mean_image_distance_px": float(px) if _finite(px) else float(never_visible_px),
        "fov_exit_fraction": 1.0 - float(vis) if _finite(vis) else 1.0,
        "failed": 1.0 if row.get("outcome") in FAILED_OUTCOMES else 0.0,
    }


def loss_of_terms(t: dict) -> float:
    return (t["rmse_m"] + W_UV * t["mean_image_distance_px"] / D_NORM_PX + W_FOV * t["fov_exit_fraction"]
            + W_FAIL * t["failed"])


def composite_loss(rows: list[dict], never_visible_px: float) -> tuple[float, dict]:
    """(loss averaged over the rows, each term averaged over the rows; 'failed' is then the failed share)."""
    if not rows:
        raise ValueError("composite_loss needs at least one scenario row")
    terms = [scenario_terms(r, never_visible_px) for r in rows]
    mean = {k: sum(t[k] for t in terms) / len(terms) for k in TERMS}
    return sum(loss_of_terms(t) for t in terms) / len(terms), mean
