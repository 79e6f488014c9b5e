"""``tag_detect_ms`` for ``copa bench``: detection + PnP on one 640 x 480 frame with the bundle, one core.

``bench_tag_detect(n) -> {"p50", "p99", "n"}`` (ms). The frame is a synthetic view
(``synthetic.synthetic_view``, the default bundle and calibration) at a typical following pose --
2.5 m from the bundle, seen 30 deg off its normal and 15 deg off the optical axis, lens distortion
and grey-level noise -- until the simulator's renderer provides rendered frames (pass ``frame``).
The process is pinned to one CPU and OpenCV to one thread for the measurement (both restored).

``python -m uav_agent.perception.bench -n 2000`` prints one JSON object.
"""

from __future__ import annotations

import argparse
import json
import os
import time

import numpy as np

from common.bundle import load_bundle
from common.camera import DEFAULT_CALIBRATION, load_calibration
from uav_agent.control.bench import pin_to_one_core
from uav_agent.perception.config import PerceptionConfig
from uav_agent.perception.detector import BundleDetector

BENCH_POSE = dict(range_m=2.5, view_tilt_deg=30.0, view_azimuth_deg=20.0, off_axis_deg=15.0, off_axis_dir_deg=30.0)


def bench_frame(bundle=None, calib=None, seed: int = 0) -> np.ndarray:
    """The benchmark's synthetic mono8 frame (see the module docstring)."""
    from uav_agent.perception.synthetic import camera_pose_looking_at, synthetic_view

    bundle = bundle or load_bundle()
    calib = calib or load_calibration(DEFAULT_CALIBRATION)
    R_C_N, p_N_in_C = camera_pose_looking_at(**BENCH_POSE)
    return synthetic_view(bundle, calib, R_C_N, p_N_in_C, noise_sigma=2.0, rng=np.random.default_rng(seed))


def bench_tag_detect(n: int = 1000, frame: np.ndarray | None = None, bundle=None, calib=None,
                     cfg: PerceptionConfig | None = None, warmup: int = 20, stream_rate_hz: float | None = None) -> dict:
    """p50 / p99 (ms) of ``BundleDetector.detect`` (tags, corners, PnP, covariance) over n runs.

    stream_rate_hz None: every run is a cold frame (seq 0, the whole-frame search); a rate (Hz): the
    runs are consecutive frames of a camera at that rate (the tracked search around the last tags)."""
    import cv2

    if n <= 0:
        raise ValueError(f"n must be > 0, got {n}")
    bundle = bundle or load_bundle()
    calib = calib or load_calibration(DEFAULT_CALIBRATION)
    frame = bench_frame(bundle, calib) if frame is None else frame
    detector = BundleDetector(bundle, calib, cfg)
    try:
        affinity = os.sched_getaffinity(0)
    except (AttributeError, OSError):
        affinity = None
    threads = cv2.getNumThreads()
    pin_to_one_core()
    cv2.setNumThreads(1)
    try:
        def frame_args(i: int) -> tuple[float, int]:
            return (0.0, 0) if stream_rate_hz is None else (i / stream_rate_hz, i + 1)

        for i in range(warmup):
            detector.detect_image(frame, *frame_args(i))
        samples = np.empty(n)
        for i in range(n):
            stamp_s, seq = frame_args(warmup + i)
            t0 = time.perf_counter()
            detector.detect_image(frame, stamp_s, seq)
            samples[i] = (time.perf_counter() - t0) * 1e3
    finally:
        cv2.setNumThreads(threads)
        if affinity is not None:
            os.sched_setaffinity(0, affinity)
    return {"p50": float(np.percentile(samples, 50)), "p99": float(np.percentile(samples, 99)), "n": int(n)}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description="tag_detect_ms: detection + PnP on one core")
    parser.add_argument("-n", type=int, default=2000, help="timed detections (default 2000)")
    args = parser.parse_args(argv)
    print(json.dumps({"tag_detect_ms": bench_tag_detect(args.n)}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
