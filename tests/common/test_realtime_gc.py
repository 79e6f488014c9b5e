"""common.realtime: the pacer collects cyclic garbage only when asked, between cycles."""

import gc

import pytest

from common.rate import RateLoop
from common.realtime import GcConfig, GcPacer, freeze_heap, paced_gc


class _Cycle:
    def __init__(self):
        self.me = self  # a reference cycle: only the cyclic collector frees it


def _cycles(n: int) -> None:
    for _ in range(n):
        _Cycle()


def _alive() -> int:
    return sum(1 for o in gc.get_objects() if type(o) is _Cycle)


@pytest.fixture
def restore_gc():
    was = gc.isenabled()
    yield
    gc.unfreeze()
    (gc.enable if was else gc.disable)()


def test_garbage_waits_for_the_pacer_then_goes(restore_gc):
    clock = [0.0]
    pacer = GcPacer(GcConfig(full_every_s=10.0), clock=lambda: clock[0])
    try:
        assert not gc.isenabled() and pacer.frozen > 0
        _cycles(5000)  # far past CPython's generation-0 threshold: nothing collects on its own
        assert _alive() == 5000
        gens = []
        for _ in range(200):
            gens.append(pacer.after_cycle())
            if _alive() == 0:
                break
        assert _alive() == 0 and 0 in gens
        assert pacer.after_cycle() is None  # nothing due: no collection, no pause
        clock[0] = 10.0
        assert pacer.after_cycle(busy=True) is None  # busy: full collections wait longer
        assert pacer.after_cycle() == 2  # the periodic full collection
        clock[0] = 20.0 + 1e-6
        assert pacer.after_cycle() == 2
        clock[0] += GcConfig().full_busy_every_s
        assert pacer.after_cycle(busy=True) == 2
        c = pacer.counters()
        assert c["gc_full_collections"] == 3 and c["gc_young_collections"] >= 1
        assert c["gc_full_max_pause_ms"] >= 0 and isinstance(c["gc_young_max_pause_ms"], int)
    finally:
        pacer.close()
    assert gc.isenabled() and gc.get_freeze_count() == 0  # as it was


def test_paced_gc_restores_on_exit(restore_gc):
    with paced_gc(GcConfig()) as pacer:
        assert not gc.isenabled() and pacer.frozen > 0
    assert gc.isenabled() and gc.get_freeze_count() == 0


def test_unpaced_leaves_the_collector_alone(restore_gc):
    p = GcPacer(GcConfig(paced=False, freeze_after_start=False))
    assert gc.isenabled() and p.after_cycle() is None and p.frozen == 0
    p.close()
    assert gc.isenabled()


def test_freeze_moves_the_heap_out_of_collections(restore_gc):
    assert freeze_heap() > 1000
    assert gc.get_freeze_count() > 1000


def test_rate_loop_runs_after_step_between_steps():
    calls = []
    t = [0.0]
    loop = RateLoop(100.0, clock=lambda: t[0], sleep=lambda s: t.__setitem__(0, t[0] + s))

    def step():
        calls.append("step")
        return len(calls) < 5

    loop.run(step, after_step=lambda: calls.append("after"))
    assert calls == ["step", "after", "step", "after", "step"]
