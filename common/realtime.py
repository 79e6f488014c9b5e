"""Garbage collection for a node with a real-time loop.

CPython's cyclic collector runs in whichever thread happens to allocate, holding the GIL: a full
(generation-2) collection walks every tracked object, and in an agent that has imported casadi,
osqp, cv2, zenoh and rerun that is ~10^5 objects, 35-220 ms on this project's 2-core machine, long
enough to starve the setpoint stream past PX4's 100 ms expectation. So a node with such a loop:

- ``freeze_heap()`` once start-up is done: everything built so far (modules, models, solvers) moves
  to the permanent generation, which no collection walks again;
- ``GcPacer``: automatic collection off; the loop calls ``after_cycle(now_s, busy)`` right after
  its output has left, and the pacer runs what the collector would have run, there, in the loop's
  slack, never in the middle of a cycle or in another thread: the young generations when their
  allocation counts pass CPython's thresholds (a few ms), a full collection every ``full_every_s``
  while the loop is not ``busy`` (the UAV agent: not streaming setpoints), and while it is, only
  every ``full_busy_every_s`` (a full collection of the flight's heap still takes 30-70 ms here).

Objects without reference cycles are freed by reference counting either way; only cyclic garbage
waits for the pacer. ``close()`` restores automatic collection and
unfreezes (for a node run inside another program, e.g. a test).
"""

from __future__ import annotations

import gc
import math
import time
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import Iterator

from pydantic import Field

from common.config import StrictModel


class GcConfig(StrictModel):
    """How a real-time node collects garbage (module docstring)."""

    paced: bool = Field(True, description="collect only between control cycles (automatic collection off)")
    freeze_after_start: bool = Field(True, description="move the start-up heap out of every later collection")
    full_every_s: float = Field(30.0, gt=0.0, le=3600.0,
                                description="a full collection this often while the loop is not busy (s)")
    full_busy_every_s: float = Field(600.0, gt=0.0, le=86400.0,
                                     description="... and this often while it is (s; e.g. streaming setpoints)")


def freeze_heap() -> int:
    """Collect once, then move every surviving object to the permanent generation; returns how many."""
    gc.collect()
    gc.freeze()
    return gc.get_freeze_count()


@dataclass
class GcStats:
    """Collections run by the pacer per generation, and the longest pause of each (ms)."""

    collections: list[int] = field(default_factory=lambda: [0, 0, 0])
    max_pause_ms: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])


class GcPacer:
    """Collects garbage between a loop's cycles (module docstring); one per process."""

    def __init__(self, cfg: GcConfig, clock=time.monotonic):
        self.cfg = cfg
        self._clock = clock
        self.stats = GcStats()
        self.frozen = freeze_heap() if cfg.freeze_after_start else 0
        self._thresholds = gc.get_threshold()
        self._was_enabled = gc.isenabled()
        self._last_full_s = clock()
        if cfg.paced:
            gc.disable()

    def after_cycle(self, now_s: float | None = None, busy: bool = False) -> int | None:
        """Run at most one collection, the one due; returns its generation (None: nothing due).
        busy: the loop's outputs are critical now (full collections are rarer)."""
        if not self.cfg.paced:
            return None
        now_s = self._clock() if now_s is None else now_s
        counts = gc.get_count()
        if now_s - self._last_full_s >= (self.cfg.full_busy_every_s if busy else self.cfg.full_every_s):
            gen = 2
        elif counts[1] >= self._thresholds[1]:
            gen = 1
        elif counts[0] >= self._thresholds[0]:
            gen = 0
        else:
            return None
        t0 = time.perf_counter()
        gc.collect(gen)
        pause_ms = 1e3 * (time.perf_counter() - t0)
        if gen == 2:
            self._last_full_s = now_s
        self.stats.collections[gen] += 1
        self.stats.max_pause_ms[gen] = max(self.stats.max_pause_ms[gen], pause_ms)
        return gen

    def counters(self) -> dict[str, int]:
        """For a status message: young (generations 0-1) and full collections, and the longest
        pause of each (ms, rounded up)."""
        c, p = self.stats.collections, self.stats.max_pause_ms
        return {"gc_young_collections": c[0] + c[1], "gc_young_max_pause_ms": math.ceil(max(p[0], p[1])),
                "gc_full_collections": c[2], "gc_full_max_pause_ms": math.ceil(p[2])}

    def close(self) -> None:
        """Automatic collection as it was before the pacer."""
        if self.cfg.paced and self._was_enabled:
            gc.enable()
        if self.frozen:
            gc.unfreeze()  # back into the oldest generation: a process that goes on collects them again
            self.frozen = 0


@contextmanager
def paced_gc(cfg: GcConfig) -> Iterator[GcPacer]:
    """A ``GcPacer`` for the duration of a loop (``RateLoop.run(..., after_step=pacer.after_cycle)``)."""
    pacer = GcPacer(cfg)
    try:
        yield pacer
    finally:
        pacer.close()
