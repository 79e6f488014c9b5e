"""``copa experiment gimbal-conditions``: the four scenarios as the paper states them, what a trial
measures (on synthetic series), and a short run's outputs."""

import json
import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from common.rotations import quat_from_axis_angle
from experiments.gimbal_conditions import condition_scenario, condition_stats, fov_exits, pitch_rad, ugv_circle
from experiments.gimbal_conditions.conditions import required_accel_m_s2
from experiments.trial import load_base_scenario
from sim.scenario import Scenario

ROOT = Path(__file__).resolve().parents[2]


def test_the_four_conditions_are_the_papers():
    base = load_base_scenario("scenarios/gimbal_conditions.yaml")
    want = {"a": (0.5, 0.5, 1.0), "b": (0.5, 0.9, 1.0), "c": (0.8, 0.9, 1.0), "d": (0.8, 0.9, 1.8)}
    for c, (w_ugv, w_rel, r_rel) in want.items():
        sc = condition_scenario(base, c)
        Scenario.model_validate(sc.model_dump())  # a valid scenario
        u = ugv_circle(sc)
        assert u["speed_m_s"] == 1.0 and u["omega_rad_s"] == w_ugv and u["radius_m"] == pytest.approx(1.0 / w_ugv)
        assert sc.ugv_schedule() == [(0.0, 1.0, w_ugv)] and sc.initial.ugv_speed_m_s == 1.0
        ref = sc.build_reference()
        assert (ref.radius_m, ref.rate_rad_s, ref.height_m) == (r_rel, w_rel, 2.0)
        assert sc.duration_s == 60.0 and sc.seed == base.seed and sc.name == f"gimbal_conditions-{c}"
    fast = condition_scenario(base, "c", ugv_speed_m_s=2.0)
    assert ugv_circle(fast)["radius_m"] == pytest.approx(2.5) and fast.initial.ugv_speed_m_s == 2.0
    with pytest.raises(ValueError, match="scripted"):
        condition_scenario(load_base_scenario("scenarios/random.yaml"), "a")
    # (d) asks 1.8 m x (1.7 rad/s)^2 + 0.8 m/s^2 = 6.0 m/s^2 of perfect tracking: 31 deg of tilt
    assert required_accel_m_s2(1.0, 0.8, 0.9, 1.8) == pytest.approx(6.002)


def test_pitch_gimbal_range_and_vertical_fov_exits_of_a_series():
    K = 101
    t = np.arange(K) * 0.1
    pitch = np.where(t < 2.0, math.radians(60.0), math.radians(30.0) * np.sin(t))  # the start's 60 deg is not counted
    q = np.array([quat_from_axis_angle(np.array([0.0, 1.0, 0.0]), p) for p in pitch])
    assert pitch_rad(q) == pytest.approx(pitch)
    theta = np.where(t > 8.0, math.radians(82.8), math.radians(-40.0))
    u = np.zeros(K)
    v = np.zeros(K)
    vis = np.ones(K, bool)
    vis[[10, 11, 12, 50, 70]] = False
    v[[10, 11, 12, 50]] = 300.0  # out through the bottom edge: two episodes, 4 frames
    u[70] = 400.0  # out through a side
    s = condition_stats({"t": t, "q_N_B": q, "gimbal_angle": theta, "u_I": u, "v_I": v, "visible": vis},
                        settle_s=2.0, gimbal_limit_rad=math.radians(83.0), u_max_px=320.0, v_max_px=240.0)
    assert s["peak_pitch_deg"] == pytest.approx(30.0, abs=0.1) and s["peak_pitch_all_deg"] == pytest.approx(60.0)
    assert (s["gimbal_min_deg"], s["gimbal_max_deg"]) == pytest.approx((-40.0, 82.8))
    assert s["gimbal_reaches_limit"] and s["gimbal_at_limit_fraction"] == pytest.approx(20 / 81)
    assert (s["vfov_exit_frames"], s["vfov_exit_episodes"], s["hfov_exit_frames"], s["invisible_frames"]) == (4, 2, 1, 5)
    assert s["vfov_exit_time_s"] == pytest.approx(0.4)
    assert fov_exits(u, v, np.ones(K, bool), 320.0, 240.0, 0.1)["vfov_exit_frames"] == 0  # visible: no exit


def test_a_short_run_writes_summary_report_and_figure(tmp_path):
    out = tmp_path / "gc"
    env = {**os.environ, "MPLBACKEND": "Agg", "COLUMNS": "120", "PYTHONPATH": str(ROOT)}
    argv = ["experiment", "gimbal-conditions", "--duration", "3", "--settle", "1", "--workers", "2", "--out", str(out)]
    r = subprocess.run([sys.executable, "-m", "experiments.cli", *argv], cwd=ROOT, env=env, capture_output=True,
                       text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-3000:] + r.stdout[-2000:]
    s = json.loads((out / "summary.json").read_text())
    assert [(e["condition"], e["predictor"]) for e in s["conditions"]] == [(c, "zoh") for c in "abcd"]
    for e in s["conditions"]:
        assert e["duration_s"] == pytest.approx(3.0) and e["settle_s"] == 1.0
        assert 0.0 <= e["peak_pitch_deg"] < 90.0 and -83.5 <= e["gimbal_min_deg"] <= e["gimbal_max_deg"] <= 83.5
        assert e["vfov_exit_frames"] >= 0 and 0.0 <= e["visibility_rate"] <= 1.0 and e["rmse_m"] >= 0.0
    by = {e["condition"]: e for e in s["conditions"]}
    assert (by["d"]["r_rel_m"], by["d"]["omega_ugv_rad_s"], by["d"]["paper_peak_pitch_deg"]) == (1.8, 0.8, 33.0)
    assert s["envelope"]["methods"]["zoh"]["windows"] == 4 * 30
    assert s["provenance"]["argv"] == argv
    assert "43" in (out / "report.md").read_text() and "## Envelope" in (out / "report.md").read_text()
    assert (out / "gimbal_conditions.png").stat().st_size > 50_000
    # trials are stored as they finish: a second run needs --resume, which reruns nothing
    again = subprocess.run([sys.executable, "-m", "experiments.cli", *argv, "--resume"], cwd=ROOT, env=env,
                           capture_output=True, text=True, timeout=300)
    assert again.returncode == 0 and "4 of 4 trials already in" in again.stdout
