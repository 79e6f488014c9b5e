"""common.rate.RateLoop on a fake clock: sleeps to the deadline, counts overruns, skips frames."""

import threading

import pytest

from common.rate import RateLoop


class FakeTime:
    def __init__(self):
        self.t = 100.0

    def clock(self):
        return self.t

    def sleep(self, dt):
        assert dt >= 0
        self.t += dt


def test_keeps_rate_and_counts_overruns():
    ft = FakeTime()
    loop = RateLoop(50.0, clock=ft.clock, sleep=ft.sleep)
    loop.start()
    work = [0.005] * 10 + [0.025] + [0.005] * 5 + [0.11] + [0.005] * 3  # s per step
    starts = []
    for w in work:
        starts.append(ft.t)
        ft.t += w
        loop.wait()
    assert loop.frames == len(work)
    assert loop.overruns == 2
    assert loop.max_lateness_s == pytest.approx(0.09)  # the 110 ms step, started on its deadline
    assert loop.skipped == 4  # it dropped whole periods instead of bunching them
    # on-time frames start exactly one period apart
    assert starts[1] - starts[0] == pytest.approx(0.02)
    assert starts[5] - starts[4] == pytest.approx(0.02)
    stats = loop.stats().as_dict()
    assert stats["overruns"] == 2 and stats["frames"] == len(work)


def test_late_by_less_than_a_period_keeps_the_schedule():
    ft = FakeTime()
    loop = RateLoop(10.0, clock=ft.clock, sleep=ft.sleep)
    loop.start()
    t0 = ft.t
    ft.t += 0.15  # 50 ms late
    assert loop.wait() is True
    ft.t += 0.01
    assert loop.wait() is False
    assert ft.t == pytest.approx(t0 + 0.2)  # back on the original grid
    assert loop.skipped == 0


def test_run_stops_on_duration_event_or_false():
    ft = FakeTime()
    n = []
    stats = RateLoop(100.0, clock=ft.clock, sleep=ft.sleep).run(lambda: n.append(1), duration_s=0.5)
    assert len(n) == pytest.approx(50, abs=1) and stats.rate_hz == pytest.approx(100.0, rel=0.05)
    stop = threading.Event()
    stop.set()
    assert RateLoop(100.0, clock=ft.clock, sleep=ft.sleep).run(lambda: n.append(1), stop=stop).frames == 0
    calls = []
    RateLoop(100.0, clock=ft.clock, sleep=ft.sleep).run(lambda: calls.append(1) or len(calls) < 3)
    assert len(calls) == 3


def test_rate_must_be_positive():
    with pytest.raises(ValueError):
        RateLoop(0.0)
