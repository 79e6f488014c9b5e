"""Faults injected by the simulated vehicle (``copa sim vehicle --fault-plan FILE``; the plan's
format and catalogue: ``uav_agent.fault_injection``). Times are relative to the vehicle's first
OFFBOARD entry; each start and end is logged with its wall-clock time beside the plan
(``<plan>.events.jsonl``), and at exit the vehicle's counters.

- ``camera-freeze``: the camera keeps publishing the last image taken before the fault, under new
  stamps and sequence numbers (a frozen sensor behind a live driver);
- ``camera-drop``: frames are taken (their sequence numbers run on) but none is published;
- ``tag-garbage``: each frame's 16 px blocks are shuffled (fixed seed): the bundle's tags are noise;
- ``gimbal-stuck``: the gimbal servo ignores its commands (holds still);
- ``attitude-delayed``: ATTITUDE and ATTITUDE_QUATERNION are sent ``ATTITUDE_DELAY_S`` late (their
  ``time_boot_ms`` is the time they describe, as PX4's would be), in order;
- ``fc-link-loss``: no MAVLink either way (incoming datagrams are read and dropped, nothing is
  sent); the commander's offboard-loss failsafe then acts as PX4's does.
"""

from __future__ import annotations

import collections
import logging
import time
from pathlib import Path

import numpy as np

from uav_agent.fault_injection import ATTITUDE_DELAY_S, EventLog, FaultSchedule, events_path, load_plan

log = logging.getLogger(__name__)

ATTITUDE_MESSAGES = frozenset({"ATTITUDE", "ATTITUDE_QUATERNION"})
SCRAMBLE_BLOCK_PX = 16


def scramble_blocks(image: np.ndarray, rng: np.random.Generator, block_px: int = SCRAMBLE_BLOCK_PX) -> np.ndarray:
    """A copy of ``image`` ((H, W) or (H, W, C)) with its block_px x block_px blocks shuffled (the
    border that does not fill a block stays)."""
    out = image.copy()
    h, w = image.shape[0] // block_px, image.shape[1] // block_px
    if h * w < 2:
        return out
    rest = image.shape[2:]
    core = image[:h * block_px, :w * block_px]
    blocks = core.reshape(h, block_px, w, block_px, *rest).swapaxes(1, 2).reshape(h * w, block_px, block_px, *rest)
    shuffled = blocks[rng.permutation(h * w)]
    out[:h * block_px, :w * block_px] = shuffled.reshape(h, w, block_px, block_px, *rest).swapaxes(1, 2).reshape(
        h * block_px, w * block_px, *rest)
    return out


class FaultyEndpoint:
    """The vehicle's MAVLink endpoint with ``fc-link-loss`` and ``attitude-delayed`` applied;
    everything else passes to the real one."""

    def __init__(self, endpoint, faults: "VehicleFaults", clock=time.monotonic):
        self._real = endpoint
        self._faults = faults
        self._clock = clock
        self._delayed: collections.deque = collections.deque()  # (due_s, msg), in send order
        self.dropped_in = self.dropped_out = self.delayed = 0

    def poll(self):
        msgs = self._real.poll()
        if self._faults.active("fc-link-loss"):
            self.dropped_in += len(msgs)
            return []
        return msgs

    def send(self, msg) -> None:
        if self._faults.active("fc-link-loss"):
            self.dropped_out += 1
            return
        late = self._faults.active("attitude-delayed")
        if msg.get_type() in ATTITUDE_MESSAGES and (late or self._delayed):
            self._delayed.append((self._clock() + (ATTITUDE_DELAY_S if late else 0.0), msg))  # keeps the order
            self.delayed += int(late)
            self.flush()
            return
        self._real.send(msg)

    def flush(self) -> None:
        now = self._clock()
        while self._delayed and self._delayed[0][0] <= now:
            _, msg = self._delayed.popleft()
            if self._faults.active("fc-link-loss"):
                self.dropped_out += 1
            else:
                self._real.send(msg)

    def __getattr__(self, name):
        return getattr(self._real, name)


class VehicleFaults:
    """The vehicle-side faults of a plan file; ``attach(node)`` wires them into a
    ``SimVehicleNode`` (its endpoint, camera and gimbal) and its tick hooks."""

    def __init__(self, plan_path: str | Path, seed: int = 0, wall_clock=time.time):
        plan = load_plan(plan_path)
        self.schedule = FaultSchedule(plan.specs("vehicle"), EventLog(events_path(plan_path)))
        self._wall = wall_clock
        self._rng = np.random.default_rng(seed)
        self._last_image: np.ndarray | None = None
        self._frozen: np.ndarray | None = None
        self.node = None
        self.endpoint: FaultyEndpoint | None = None
        self.frames_frozen = self.frames_dropped = self.frames_scrambled = 0

    def active(self, name: str) -> bool:
        return self.schedule.active(name)

    def attach(self, node) -> "VehicleFaults":
        self.node = node
        self.endpoint = FaultyEndpoint(node.endpoint, self)
        node.endpoint = self.endpoint
        node.vehicle.endpoint = self.endpoint
        for sink in node.frame_sinks:
            if hasattr(sink, "image_filter"):
                sink.image_filter = self.camera_image
        node.tick_hooks.insert(0, self.tick)
        if self.schedule.specs:
            log.warning("sim vehicle: FAULT INJECTION %s", ", ".join(
                f"{s.name}@{s.start_s:g}s+{s.duration_s:g}s" for s in self.schedule.specs))
        return self

    def tick(self) -> None:
        """Once per loop tick: anchor at the first OFFBOARD, start / end faults, flush late messages."""
        v = self.node.vehicle
        now = self._wall()
        if self.schedule.origin_s is None and v.entered_offboard:
            self.schedule.start(now)
        for spec, ev in self.schedule.update(now):
            log.warning("sim vehicle: fault %s %s", spec.name, "starts" if ev == "start" else "ends")
        v.gimbal_stuck = self.active("gimbal-stuck")
        self.endpoint.flush()

    def camera_image(self, image: np.ndarray) -> np.ndarray | None:
        """The image the camera publishes instead of ``image`` (None: nothing)."""
        if self.active("camera-drop"):
            self.frames_dropped += 1
            return None
        if self.active("camera-freeze") and self._last_image is not None:
            if self._frozen is None:
                self._frozen = self._last_image
            self.frames_frozen += 1
            return self._frozen
        self._frozen = None
        if self.active("tag-garbage"):
            self.frames_scrambled += 1
            return scramble_blocks(image, self._rng)
        self._last_image = image
        return image

    def counters(self) -> dict[str, int]:
        e = self.endpoint
        return {"frames_frozen": self.frames_frozen, "frames_dropped": self.frames_dropped,
                "frames_scrambled": self.frames_scrambled, "mavlink_dropped_in": e.dropped_in if e else 0,
                "mavlink_dropped_out": e.dropped_out if e else 0, "attitude_delayed": e.delayed if e else 0}

    def close(self, node_counters: dict | None = None) -> None:
        """Log the final counters (the vehicle's and the injections')."""
        self.schedule.log.write("vehicle", "counters", self._wall(), counters={**(node_counters or {}),
                                                                               **self.counters()})
