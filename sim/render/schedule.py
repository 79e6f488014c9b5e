"""When the simulated camera captures and when its frames arrive, on the controller's clock.

The simulator advances in controller steps k (t = k / controller_hz, 100 Hz). Frame i is
captured at the first step at or after i / camera_hz (30 Hz on average: steps 0, 4, 7, 10, 14,
...; its stamp is that step's time, the mid-exposure time of the render) and delivered
``latency_steps`` later (latency_s rounded to steps), plus an optional uniform jitter of
+- latency_jitter_s (rounded to steps), never before the frame before it (frames stay in order).

``CameraSchedule`` is the pure timetable; ``FrameDelay`` is the queue a host pushes rendered
frames into and pops the delivered ones from::

    sched = CameraSchedule.from_config(sim_cfg.rates, sim_cfg.render)
    delay = FrameDelay(sched, rng)
    for k in range(n_steps):
        if sched.is_capture_step(k):
            delay.push(k, renderer.render(world_at(k)))
        for k_capture, image in delay.pop_due(k):
            ...  # the frame captured at step k_capture is available at step k
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass
from typing import Any

import numpy as np

_EPS = 1e-9


@dataclass(frozen=True)
class CameraSchedule:
    """controller_hz (steps per s), camera_hz (<= controller_hz), latency_s >= 0,
    latency_jitter_s >= 0."""

    controller_hz: float
    camera_hz: float
    latency_s: float = 0.0
    latency_jitter_s: float = 0.0

    def __post_init__(self):
        vals = (self.controller_hz, self.camera_hz, self.latency_s, self.latency_jitter_s)
        if not all(math.isfinite(v) for v in vals):
            raise ValueError(f"camera schedule values must be finite, got {vals}")
        if self.controller_hz <= 0 or self.camera_hz <= 0 or self.camera_hz > self.controller_hz + _EPS:
            raise ValueError(f"need 0 < camera_hz ({self.camera_hz}) <= controller_hz ({self.controller_hz})")
        if self.latency_s < 0 or self.latency_jitter_s < 0:
            raise ValueError("latency_s and latency_jitter_s must be >= 0")

    @classmethod
    def from_config(cls, rates, render) -> "CameraSchedule":
        """From ``SimConfig.rates`` (controller_hz) and ``SimConfig.render`` (rate_hz, latency)."""
        return cls(rates.controller_hz, render.rate_hz, render.latency_s, render.latency_jitter_s)

    @property
    def step_s(self) -> float:
        return 1.0 / self.controller_hz

    @property
    def latency_steps(self) -> int:
        return int(round(self.latency_s * self.controller_hz))

    @property
    def jitter_steps(self) -> int:
        return int(round(self.latency_jitter_s * self.controller_hz))

    def capture_step(self, i: int) -> int:
        """The step at which frame i (0, 1, ...) is captured."""
        return int(math.ceil(i * self.controller_hz / self.camera_hz - _EPS))

    def frame_index(self, k: int) -> int:
        """The newest frame captured at or before step k."""
        return int(math.floor(k * self.camera_hz / self.controller_hz + _EPS))

    def is_capture_step(self, k: int) -> bool:
        return k >= 0 and self.capture_step(self.frame_index(k)) == k

    def capture_time_s(self, k: int) -> float:
        """The stamp of a frame captured at step k (s): the step's time."""
        return k / self.controller_hz

    def capture_steps(self, n_steps: int) -> np.ndarray:
        """All capture steps in [0, n_steps)."""
        n = self.frame_index(max(n_steps - 1, 0)) + 1
        ks = np.array([self.capture_step(i) for i in range(n)], dtype=int)
        return ks[ks < n_steps]

    def delivery_step(self, k_capture: int, rng: np.random.Generator | None = None) -> int:
        """Step at which a frame captured at k_capture arrives (without the ordering rule)."""
        j = self.jitter_steps
        extra = int(rng.integers(-j, j + 1)) if (j and rng is not None) else 0
        return k_capture + max(0, self.latency_steps + extra)


class FrameDelay:
    """FIFO of captured frames until their delivery step (see the module docstring)."""

    def __init__(self, schedule: CameraSchedule, rng: np.random.Generator | None = None):
        self.schedule = schedule
        self.rng = rng
        self._q: deque[tuple[int, int, Any]] = deque()
        self._last_delivery = -1

    def push(self, k_capture: int, frame: Any) -> int:
        """Queue a frame captured at step k_capture; returns its delivery step."""
        k_del = max(self.schedule.delivery_step(k_capture, self.rng), self._last_delivery)
        self._last_delivery = k_del
        self._q.append((k_del, k_capture, frame))
        return k_del

    def pop_due(self, k: int) -> list[tuple[int, Any]]:
        """Frames delivered at or before step k, oldest first, as (k_capture, frame)."""
        out = []
        while self._q and self._q[0][0] <= k:
            _, kc, f = self._q.popleft()
            out.append((kc, f))
        return out

    def __len__(self) -> int:
        return len(self._q)
