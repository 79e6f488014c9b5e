"""The envelope counts (experiments/envelope.py) on synthetic series with known windows over."""

import math

import numpy as np
import pytest

from experiments.envelope import (envelope_counts, envelope_summary, report_lines, summarize_envelope, trial_envelope,
                                  ugv_velocity_in_W, window_speed_accel)

DT = 0.01  # 10 ms samples: 10 per 0.1 s window


def ramp(windows: int, accel_by_window: dict[int, float], v0=(0.0, 0.0, 0.0)) -> np.ndarray:
    """Velocities (K = 10 windows + 1, 3): constant acceleration along x within each window."""
    a = np.zeros(10 * windows)
    for w, acc in accel_by_window.items():
        a[10 * w:10 * (w + 1)] = acc
    vx = v0[0] + np.concatenate([[0.0], np.cumsum(a) * DT])
    v = np.zeros((vx.size, 3))
    v[:, 0], v[:, 1], v[:, 2] = vx, v0[1], v0[2]
    return v


def test_window_means_are_the_windows_mean_speed_and_acceleration():
    v = ramp(4, {1: 4.0, 2: -2.0}, v0=(5.0, 0.0, 0.0))
    speed, accel = window_speed_accel(v, DT)
    assert accel == pytest.approx([0.0, 4.0, 2.0, 0.0])
    assert speed == pytest.approx([5.0, 5.2, 5.3, 5.2])  # time means of |v| (linear in each window)
    # a partial last window is dropped; fewer than one window gives none
    assert window_speed_accel(v[:-3], DT)[0].size == 3 and window_speed_accel(v[:5], DT)[0].size == 0


def test_counts_know_which_windows_are_over_and_which_follow_the_ugv():
    # 25 windows: the UAV over in 2, 3 (accel 4) and 20 (accel 3.5); the UGV over in 3 only (3.5)
    uav = ramp(25, {2: 4.0, 3: 4.0, 20: 3.5})
    ugv = ramp(25, {3: 3.5, 5: 3.0})  # window 5 sits exactly at the limit: not over
    c = envelope_counts(uav, ugv[:, :2], DT, 12.0, 3.0)
    assert c["env_windows"] == 25
    assert (c["env_uav_over"], c["env_uav_accel_over"], c["env_uav_speed_over"]) == (3, 3, 0)
    assert c["env_ugv_over"] == 1
    assert c["env_uav_over_with_ugv"] == 1  # window 3
    assert c["env_uav_over_after_ugv"] == 1  # window 2 precedes the UGV's; window 20 is 1.7 s after
    assert c["env_uav_accel_peak_m_s2"] == pytest.approx(4.0) and c["env_ugv_accel_peak_m_s2"] == pytest.approx(3.5)
    # within the 1 s after a UGV exceedance counts as 'after the UGV'
    late = envelope_counts(ramp(25, {13: 5.0}), ugv[:, :2], DT, 12.0, 3.0)
    assert (late["env_uav_over"], late["env_uav_over_with_ugv"], late["env_uav_over_after_ugv"]) == (1, 0, 1)
    # speed: a window whose mean speed is above 12 m/s
    fast = envelope_counts(ramp(3, {}, v0=(11.0, 5.0, 0.0)), ugv[:31, :2], DT, 12.0, 3.0)
    assert (fast["env_uav_speed_over"], fast["env_uav_accel_over"]) == (3, 0)


def test_a_turning_ugv_accelerates_sideways_at_v_omega():
    t = np.arange(0, 1.001, DT)
    v_x, yaw = np.full(t.size, 5.0), 0.8 * t  # 5 m/s at 0.8 rad/s: 4 m/s^2 across
    v = ugv_velocity_in_W(v_x, yaw)
    assert np.linalg.norm(v, axis=1) == pytest.approx(5.0)
    series = {"v_B_in_W": np.column_stack([v, np.zeros(t.size)]), "ugv_v_x": v_x, "ugv_yaw": yaw}
    c = trial_envelope(series, DT, 12.0, 3.0)
    assert c["env_windows"] == 10 and c["env_ugv_over"] == 10 and c["env_uav_over_with_ugv"] == 10
    assert c["env_ugv_accel_peak_m_s2"] == pytest.approx(4.0, rel=1e-3)


def test_summary_adds_the_windows_up_per_method():
    a = {"method": "copa", "env_windows": 100, "env_uav_over": 10, "env_uav_speed_over": 0, "env_uav_accel_over": 10,
         "env_ugv_over": 20, "env_uav_over_with_ugv": 4, "env_uav_over_after_ugv": 6, "env_uav_speed_peak_m_s": 7.0,
         "env_uav_accel_peak_m_s2": 5.0, "env_ugv_speed_peak_m_s": 6.0, "env_ugv_accel_peak_m_s2": 4.2}
    b = {**a, "env_uav_over": 0, "env_uav_accel_over": 0, "env_uav_over_with_ugv": 0, "env_uav_over_after_ugv": 0,
         "env_uav_accel_peak_m_s2": math.nan}
    s = summarize_envelope([a, b])
    assert (s["trials"], s["windows"], s["trials_with_uav_over"]) == (2, 200, 1)
    assert s["uav_over_fraction"] == pytest.approx(0.05) and s["ugv_over_fraction"] == pytest.approx(0.2)
    assert s["uav_over_with_ugv_fraction"] == pytest.approx(0.4) and s["uav_over_after_ugv_fraction"] == pytest.approx(0.6)
    assert s["uav_accel_peak_m_s2"] == 5.0  # the NaN peak of a trial is left out
    assert summarize_envelope([{"method": "copa"}]) is None  # rows stored before the fields existed
    env = envelope_summary([a, b, {"method": "coni"}], lambda r: r["method"], ["copa", "coni"], 12.0, 3.0)
    assert env["definition"]["window_s"] == 0.1 and env["methods"]["coni"] is None
    text = "\n".join(report_lines(env))
    assert "5.00 %" in text and "no envelope data" in text


def test_ablation_rows_carry_the_window_counts_and_its_report_the_table():
    from experiments.ablation import AblationJob, run_ablation_job
    from experiments.ablation.report import report
    from experiments.ablation.stats import summarize
    from experiments.trial import load_base_scenario
    from sim.scenario import random_trial_scenario

    sc = random_trial_scenario(load_base_scenario("scenarios/random.yaml", 2.0), 0, 0).model_dump()
    row = run_ablation_job(AblationJob("zoh", sc, 0))
    assert row["env_windows"] == 20 and 0 <= row["env_uav_over"] <= 20 and row["env_ugv_over"] >= 0
    rows = [row, {**row, "predictor": "tcn"}]
    s = summarize(rows)
    s.update(event_exceedance_rate=None, events=0, config={"seed": 0, "scenario": "x", "duration_s": 2.0, "wall_s": 1.0,
                                                          "workers": 1, "trial_wall_s_mean": 1.0},
             envelope=envelope_summary(rows, lambda r: r["predictor"], ["zoh", "tcn"], 12.0, 3.0),
             provenance={"commit": "0123456789abcdef", "dirty": False, "argv": ["experiment", "ablation"],
                         "command": "copa experiment ablation"})
    text = report(s)
    assert "## Envelope" in text and "COPA, TCN" in text and "`0123456789ab`" in text


def test_provenance_is_null_outside_a_git_checkout(tmp_path, monkeypatch):
    import argparse

    import common.config
    from experiments.summary import provenance, provenance_line

    monkeypatch.setattr(common.config, "REPO_ROOT", tmp_path)
    p = provenance(argparse.Namespace(argv=["experiment", "figure8", "--out", "a b"]))
    assert (p["commit"], p["dirty"]) == (None, None)
    assert p["command"] == "copa experiment figure8 --out 'a b'"
    assert "not a git checkout" in provenance_line(p)
