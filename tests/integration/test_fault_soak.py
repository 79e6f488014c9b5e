"""``copa soak``: its figures from synthetic samples (the growth fit tells a leak from noise, gap
events are counted once), and a half-minute soak of the real loopback demo end to end (soak.json
and soak.png written, every process sampled, the exit code following the targets)."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from common.config import REPO_ROOT
from experiments.soak import gap_stats, growth_fit, repeated_scenario, rss_mb


def test_a_steady_climb_is_growth_and_allocator_noise_is_not():
    rng = np.random.default_rng(0)
    t = np.arange(0, 1800, 5.0)
    flat = 200 + rng.normal(0, 0.3, t.size) + np.where(t > 600, 1.0, 0.0)  # one 1 MB step: noise
    leak = 200 + 10.0 * t / 3600 + rng.normal(0, 0.3, t.size)  # 10 MB/h
    f, g = growth_fit(t, flat, 120.0), growth_fit(t, leak, 120.0)
    assert not f["beyond_noise"] and g["beyond_noise"]
    assert g["slope_mb_h"] == pytest.approx(10.0, abs=1.0)
    assert g["slope_ci95_mb_h"][0] < 10.0 < g["slope_ci95_mb_h"][1]
    assert growth_fit(t[:2], leak[:2], 0.0)["beyond_noise"] is None


def test_gap_events_count_runs_of_reports_above_the_limit():
    gaps = [0.01, 0.02, 0.15, 0.2, 0.25, 0.01, 0.12, 0.01]
    s = gap_stats(gaps, 100.0)
    assert s["events_over_limit"] == 2 and s["max_ms"] == pytest.approx(250.0) and s["reports"] == 8
    assert gap_stats([], 100.0)["events_over_limit"] == 0


def test_gap_percentiles_come_from_a_bounded_histogram():
    from experiments.soak import GAP_BIN_MS, GapAccumulator

    rng = np.random.default_rng(0)
    gaps_s = rng.gamma(4.0, 0.005, 200_000)  # ~20 ms median, a long tail
    acc = GapAccumulator(100.0)
    size = acc.hist.nbytes
    for k, g in enumerate(gaps_s):
        acc.add(g, 0.01 * k)
    s = acc.summary()
    assert acc.hist.nbytes == size and len(acc.per_second) == 2000  # bounded by the run's seconds
    for q, key in ((99.9, "p999_ms"), (99.0, "p99_ms")):
        exact = 1e3 * np.percentile(gaps_s, q)
        assert exact - 1e-9 <= s[key] <= exact + GAP_BIN_MS + 1e-9
    assert s["max_ms"] == pytest.approx(1e3 * gaps_s.max()) and s["reports"] == gaps_s.size
    acc.add(float("nan"))
    assert acc.reports == gaps_s.size  # a non-finite report is not a gap


def test_the_repeated_scenario_lasts_the_soak(tmp_path):
    import yaml

    from sim.scenario import load_scenario

    p = repeated_scenario("experiments/faults/scenario.yaml", 10.0, tmp_path)
    sc = load_scenario(p)
    assert sc.duration_s >= 600.0
    cmds = yaml.safe_load(p.read_text())["ugv_motion"]["commands"]
    assert all(b["t_s"] > a["t_s"] for a, b in zip(cmds, cmds[1:]))


def test_rss_of_this_process_and_of_none():
    import os

    assert rss_mb(os.getpid()) > 10.0
    assert rss_mb(2 ** 22 + 12345) is None


@pytest.mark.slow
@pytest.mark.integration
@pytest.mark.flight
@pytest.mark.timeout(180)
def test_a_half_minute_soak_of_the_loopback_demo(tmp_path):
    r = subprocess.run([sys.executable, "-m", "experiments.cli", "soak", "--minutes", "0.5", "--out", str(tmp_path)],
                       cwd=REPO_ROOT, capture_output=True, text=True, timeout=170)
    out = json.loads((tmp_path / "soak.json").read_text())
    assert out["status"] == "ok", (out["status"], r.stdout[-2000:])
    assert out["followed_s"] >= 30.0
    assert set(out["memory"]) == {"vehicle", "ugv", "uav", "demo"}
    for m in out["memory"].values():
        assert m["samples"] >= 15 and m["first_mb"] > 10.0 and m["slope_mb_h"] is not None
    g = out["setpoint_gaps"]
    assert g["vehicle"]["reports"] > 1000 and g["vehicle"]["max_ms"] > 0.0  # 50 Hz reports of a stream that flowed
    assert g["agent"]["statuses"] >= 20 and 5.0 < g["agent"]["max_ms"]  # >= 1 Hz, a 100 Hz stream
    assert (tmp_path / "soak.png").stat().st_size > 10_000
    met = out["targets"]["memory_within_noise"] and out["targets"]["no_gap_over_limit"]
    assert r.returncode == (0 if met else 1), r.stdout[-2000:]
