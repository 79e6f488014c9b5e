import numpy as np
import pytest

from sim.config import RatesConfig, RenderConfig
from sim.render.schedule import CameraSchedule, FrameDelay


def test_30_hz_on_the_100_hz_clock():
    s = CameraSchedule.from_config(RatesConfig(), RenderConfig())
    ks = s.capture_steps(3001)
    assert list(ks[:8]) == [0, 4, 7, 10, 14, 17, 20, 24]
    assert set(np.diff(ks)) == {3, 4}
    assert len(ks) == 901  # 30 s at 30 Hz, both ends
    assert [k for k in range(25) if s.is_capture_step(k)] == list(ks[:8])
    assert s.capture_time_s(7) == pytest.approx(0.07)
    assert s.latency_steps == 3 and s.delivery_step(7) == 10


def test_frames_arrive_in_order_after_the_latency_with_jitter():
    s = CameraSchedule(100.0, 30.0, latency_s=0.05, latency_jitter_s=0.02)
    d = FrameDelay(s, np.random.default_rng(0))
    got, lat = [], []
    for k in range(600):
        if s.is_capture_step(k):
            d.push(k, f"frame@{k}")
        for kc, frame in d.pop_due(k):
            assert frame == f"frame@{kc}"
            got.append(kc)
            lat.append(k - kc)
    assert got == sorted(got) and len(got) >= 175  # 180 captured in 6 s, the last few still in flight
    assert min(lat) >= 3 and max(lat) <= 7 and len(set(lat)) > 2
    exact = FrameDelay(CameraSchedule(100.0, 30.0, latency_s=0.03))
    exact.push(4, "a")
    assert exact.pop_due(6) == [] and exact.pop_due(7) == [(4, "a")] and len(exact) == 0


@pytest.mark.parametrize("args", [(100.0, 120.0), (100.0, 0.0), (100.0, 30.0, -0.1), (float("nan"), 30.0)])
def test_bad_schedules_are_refused(args):
    with pytest.raises(ValueError):
        CameraSchedule(*args)
