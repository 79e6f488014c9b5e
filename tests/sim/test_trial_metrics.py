import math

import numpy as np
import pytest

from sim.metrics import TrialExit, Outcome, compute_metrics, outcome_of, tracking_rmse


def test_known_rmse_and_image_statistics():
    K = 100
    t = np.arange(K) * 0.01
    p_ref = np.zeros((K, 3))
    p_B_in_N = np.zeros((K, 3))
    p_B_in_N[:, 0] = 0.3
    p_B_in_N[::2, 1] = 0.4  # half the samples 0.5 m off, half 0.3 m
    assert tracking_rmse(p_B_in_N, p_ref) == pytest.approx(math.sqrt(0.5 * 0.25 + 0.5 * 0.09))
    u = np.full(K, 3.0)
    v = np.full(K, 4.0)
    v[:10] = 1000.0  # not visible: must not count
    vis = np.ones(K, dtype=bool)
    vis[:10] = False
    u[10:20], v[10:20] = 6.0, 8.0
    m = compute_metrics(t, p_B_in_N, p_ref, u, v, vis, TrialExit.COMPLETED, speed_m_s=np.linspace(0, 2, K))
    assert m.visibility_rate == pytest.approx(0.9)
    d = np.r_[np.full(10, 10.0), np.full(80, 5.0)]
    assert m.mean_image_distance_px == pytest.approx(d.mean())
    assert m.std_image_distance_px == pytest.approx(d.std())
    assert m.median_image_distance_px == pytest.approx(5.0)
    assert m.max_speed_m_s == pytest.approx(2.0)
    assert m.outcome is Outcome.OUT_OF_FOV
    assert m.as_dict()["outcome"] == "out_of_fov"


def test_outcome_rules():
    vis = np.ones(10, dtype=bool)
    assert outcome_of(TrialExit.COMPLETED, vis) is Outcome.SUCCESS
    vis_lost = vis.copy()
    vis_lost[3] = False
    assert outcome_of(TrialExit.COMPLETED, vis_lost) is Outcome.OUT_OF_FOV
    # out of range wins over a lost target
    assert outcome_of(TrialExit.OUT_OF_RANGE, vis_lost) is Outcome.OUT_OF_RANGE
    assert outcome_of(TrialExit.OUT_OF_RANGE, vis) is Outcome.OUT_OF_RANGE
    for st in (TrialExit.NONFINITE, TrialExit.CRASHED, TrialExit.CONTROLLER_ERROR):
        assert outcome_of(st, vis) is Outcome.FAILED


def test_no_visible_frames_and_shapes():
    m = compute_metrics(np.arange(3.0), np.zeros((3, 3)), np.zeros((3, 3)), np.zeros(3), np.zeros(3), np.zeros(3, bool), TrialExit.COMPLETED)
    assert math.isnan(m.median_image_distance_px) and m.visibility_rate == 0.0 and m.rmse_m == 0.0
    with pytest.raises(ValueError):
        tracking_rmse(np.zeros((3, 3)), np.zeros((4, 3)))
