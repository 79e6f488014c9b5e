"""Plausibility of wheel-encoder readings against the UGV's envelope, before the odometry.

``EncoderGate.check(reading, now_s)`` decides for each reading (cumulative ticks at stamp_s, s
wall clock) whether the odometry may fold it in. An implausible reading is rejected and counted,
never averaged in; a real discontinuity of the counters (the board reset its counts, a wrap the
driver could not unwrap) is confirmed by the next reading and re-anchored, so the odometry goes on
instead of publishing -76,000 m/s.

Checks, in order (limits from ``common.config.UGVConfig`` and ``PlausibilityConfig``):

1. stamp window: a reading stamped more than ``max_stamp_future_s`` ahead of the agent's wall
   clock, or more than ``max_stamp_age_s`` behind it, is rejected (``stamp_future`` /
   ``stamp_stale``): a forged future stamp can never become the reference;
2. rising stamps: a stamp at or before the last accepted one is rejected (``stamp_not_rising``);
   after ``reanchor_after`` such readings in a row the last accepted one was the odd one out (a
   stamp from the future within the window) and the gate restarts on the newest
   (``stamp_reanchors``, the odometry is reset);
3. wheel speed: |delta ticks| x m_per_tick / dt of each wheel at most
   ``speed_margin`` x (speed_max + yaw_rate_max x track/2) (``implausible_speed``);
4. wheel acceleration: the change of each wheel's speed over the interval at most
   ``accel_margin`` x (accel_max + yaw_rate_max / yaw_rate_time_constant x track/2) plus the
   acceleration that ``quantization_ticks`` of tick noise fake (``implausible_accel``); skipped
   across gaps longer than the odometry's ``max_gap_s`` (it restarts there anyway).

A reading failing 3 or 4 is kept as a candidate. If the next reading is plausible against the
last accepted one, the candidate was a spike (``spikes``) and is dropped. If it is plausible
against the candidate instead, the counters jumped (``counter_resets``): the gate shifts its tick
offset so the candidate continues from the last accepted reading at the last wheel speeds, and
both readings go to the odometry; its filters stay warm.

Readings are anything with ``stamp_s``, ``left_ticks``, ``right_ticks``; the gate returns
``ugv_agent.odometry.EncoderReading`` with the offset applied.
"""

from __future__ import annotations

import collections
import math
from dataclasses import dataclass, field

from pydantic import Field

from common.config import StrictModel, UGVConfig
from ugv_agent.odometry import EncoderReading, TickReading


class PlausibilityConfig(StrictModel):
    """Margins of the encoder plausibility checks (the envelope itself is ``UGVConfig``'s)."""

    speed_margin: float = Field(1.5, ge=1.0, le=10.0, description="factor on the largest wheel speed")
    accel_margin: float = Field(3.0, ge=1.0, le=100.0, description="factor on the largest wheel acceleration")
    quantization_ticks: float = Field(2.0, ge=0.0, le=1000.0,
                                      description="tick noise per reading allowed for in the acceleration check")
    max_stamp_future_s: float = Field(0.25, gt=0.0, le=60.0,
                                      description="readings stamped further ahead of the agent's clock are rejected (s)")
    max_stamp_age_s: float = Field(1.0, gt=0.0, le=3600.0, description="older readings are rejected (s)")
    reanchor_after: int = Field(3, ge=1, le=1000,
                                description="readings in a row stamped before the last accepted one that restart the gate")


@dataclass
class GateResult:
    """What the odometry gets for one reading: ``readings`` to fold in (0, 1 or 2, in order) and
    ``reset``: restart the odometry first."""

    readings: list[EncoderReading] = field(default_factory=list)
    reset: bool = False


COUNTERS = ("accepted", "stamp_future", "stamp_stale", "stamp_invalid", "stamp_not_rising", "stamp_reanchors",
            "implausible_speed", "implausible_accel", "spikes", "counter_resets")


class EncoderGate:
    """Stateful plausibility filter for one UGV's encoder stream (see the module docstring)."""

    def __init__(self, ugv: UGVConfig, cfg: PlausibilityConfig | None = None, max_gap_s: float = 0.2):
        self.cfg = cfg or PlausibilityConfig()
        self.max_gap_s = float(max_gap_s)
        self.m_per_tick = 2.0 * math.pi * ugv.wheel_radius_m / ugv.encoder_ticks_per_rev
        half_track = 0.5 * ugv.track_width_m
        self.wheel_speed_max_m_s = self.cfg.speed_margin * (ugv.speed_max_m_s + ugv.yaw_rate_max_rad_s * half_track)
        yaw_accel_max = ugv.yaw_rate_max_rad_s / ugv.yaw_rate_time_constant_s
        self.wheel_accel_max_m_s2 = self.cfg.accel_margin * (ugv.accel_max_m_s2 + yaw_accel_max * half_track)
        self.counts: collections.Counter[str] = collections.Counter({k: 0 for k in COUNTERS})
        self.reset()

    def reset(self) -> None:
        """Forget the stream (the next reading is accepted as a new start)."""
        self._last: EncoderReading | None = None  # last accepted, offset applied
        self._speeds: tuple[float, float] | None = None  # wheel speeds (m/s) into _last
        self._candidate: TickReading | None = None  # raw
        self._offset = (0, 0)
        self._not_rising = 0

    # ------------------------------------------------------------------ helpers

    def _corrected(self, r: TickReading, offset: tuple[int, int] | None = None) -> EncoderReading:
        off = self._offset if offset is None else offset
        return EncoderReading(float(r.stamp_s), int(r.left_ticks) + off[0], int(r.right_ticks) + off[1])

    def _wheel_speeds(self, a: TickReading, b: TickReading) -> tuple[float, float, float]:
        """(dt, v_left, v_right) from a to b (s, m/s)."""
        dt = float(b.stamp_s) - float(a.stamp_s)
        s = self.m_per_tick / dt
        return dt, s * (int(b.left_ticks) - int(a.left_ticks)), s * (int(b.right_ticks) - int(a.right_ticks))

    def _accel_limit(self, dt: float) -> float:
        return self.wheel_accel_max_m_s2 + 2.0 * self.cfg.quantization_ticks * self.m_per_tick / (dt * dt)

    def _plausible(self, a: TickReading, b: TickReading, prev_speeds: tuple[float, float] | None) -> str | None:
        """None if b follows a plausibly, else the failed check's counter name."""
        dt, v_l, v_r = self._wheel_speeds(a, b)
        if max(abs(v_l), abs(v_r)) > self.wheel_speed_max_m_s:
            return "implausible_speed"
        if prev_speeds is not None and dt <= self.max_gap_s:
            lim = self._accel_limit(dt)
            if abs(v_l - prev_speeds[0]) / dt > lim or abs(v_r - prev_speeds[1]) / dt > lim:
                return "implausible_accel"
        return None

    def _accept(self, r: EncoderReading, out: GateResult) -> None:
        if self._last is not None and r.stamp_s - self._last.stamp_s <= self.max_gap_s:
            _, v_l, v_r = self._wheel_speeds(self._last, r)
            self._speeds = (v_l, v_r)
        else:
            self._speeds = None
        self._last = r
        self._candidate = None
        self._not_rising = 0
        self.counts["accepted"] += 1
        out.readings.append(r)

    # ------------------------------------------------------------------ the check

    def check(self, reading: TickReading, now_s: float) -> GateResult:
        """Decide on one reading (stamp s, cumulative ticks) received when the agent's wall clock
        read ``now_s`` (s)."""
        out = GateResult()
        c = self.cfg
        t = float(reading.stamp_s)
        if not math.isfinite(t):
            self.counts["stamp_invalid"] += 1
            return out
        if t - now_s > c.max_stamp_future_s:
            self.counts["stamp_future"] += 1
            return out
        if now_s - t > c.max_stamp_age_s:
            self.counts["stamp_stale"] += 1
            return out
        last = self._last
        if last is None:
            self._accept(self._corrected(reading), out)
            return out
        if t <= last.stamp_s:
            self.counts["stamp_not_rising"] += 1
            self._not_rising += 1
            if self._not_rising >= c.reanchor_after:  # the last accepted one came from the future
                self.counts["stamp_reanchors"] += 1
                r = self._corrected(reading)
                self._last, self._speeds, self._candidate = None, None, None
                out.reset = True
                self._accept(r, out)
            return out
        self._not_rising = 0
        r = self._corrected(reading)
        failed = self._plausible(last, r, self._speeds)
        if failed is None:
            if self._candidate is not None:
                self.counts["spikes"] += 1
            self._accept(r, out)
            return out
        cand = self._candidate
        if cand is not None and t > float(cand.stamp_s) and self._plausible(cand, reading, None) is None:
            # the counters jumped at the candidate: continue them from the last accepted reading
            self.counts["counter_resets"] += 1
            dt = float(cand.stamp_s) - last.stamp_s
            v_l, v_r = self._speeds if (self._speeds is not None and dt <= self.max_gap_s) else (0.0, 0.0)
            bridged = (last.left_ticks + round(v_l * dt / self.m_per_tick),
                       last.right_ticks + round(v_r * dt / self.m_per_tick))
            self._offset = (bridged[0] - int(cand.left_ticks), bridged[1] - int(cand.right_ticks))
            self._accept(self._corrected(cand), out)
            self._accept(self._corrected(reading), out)
            return out
        self.counts[failed] += 1
        self._candidate = reading
        return out

    def counters(self) -> dict[str, int]:
        return dict(self.counts)
