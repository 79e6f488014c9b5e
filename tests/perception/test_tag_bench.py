"""uav_agent.perception.bench: the tag_detect_ms benchmark runs and reports p50/p99/n (the timing
targets are measured by ``copa bench``, not asserted here)."""

import os

import pytest

from uav_agent.perception.bench import bench_frame, bench_tag_detect


def test_bench_tag_detect_reports_percentiles_and_restores_affinity():
    before = os.sched_getaffinity(0) if hasattr(os, "sched_getaffinity") else None
    out = bench_tag_detect(20, warmup=2)
    assert set(out) == {"p50", "p99", "n"} and out["n"] == 20
    assert 0 < out["p50"] <= out["p99"] < 1000
    if before is not None:
        assert os.sched_getaffinity(0) == before
    with pytest.raises(ValueError):
        bench_tag_detect(0)


def test_the_bench_frame_holds_the_bundle():
    from common.bundle import load_bundle
    from common.camera import DEFAULT_CALIBRATION, load_calibration
    from uav_agent.perception.detector import BundleDetector

    img = bench_frame()
    assert img.shape == (480, 640)
    d = BundleDetector(load_bundle(), load_calibration(DEFAULT_CALIBRATION)).detect_image(img)
    assert d.pose is not None and 27 in d.pose.tag_ids
