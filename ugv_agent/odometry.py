"""Differential-drive odometry: v_x, a_x and omega_z of the UGV from cumulative wheel ticks.

THE estimator of the UGV's motion primitives: the UGV agent runs it live and the predictor's
training data is made with it offline (``estimate_log``), so both see the same errors.

From two consecutive readings (k-1, k) taken dt_k = t_k - t_{k-1} apart, with
s = 2 pi r / ticks_per_rev the ground distance per tick (m):

    v_L = s (L_k - L_{k-1}) / dt_k,   v_R = s (R_k - R_{k-1}) / dt_k          (m/s)
    v_x = (v_L + v_R) / 2,            omega_z = (v_R - v_L) / track_width      (m/s, rad/s)
    a_x = LP[(v_x,k - v_x,k-1) / dt_k]                                         (m/s^2)

LP is a causal Butterworth low-pass (``scipy.signal.butter``, order and cutoff in config,
designed for the nominal reading rate ``sample_rate_hz``), run sample by sample with its state
(second-order sections, transposed direct form II). Optionally v_x and omega_z pass through their
own low-pass (``speed_cutoff_hz``, ``yaw_rate_cutoff_hz``): by default v_x is the raw wheel-speed
average (a low-pass would only add lag to it) and omega_z passes an 8 Hz low-pass, which halves
its tick-quantization noise (0.03 rad/s per tick of difference at 50 Hz).

Frames: N (x forward, z up). Validity: v_x and omega_z are valid from the second reading on;
a_x after ``accel_warmup_s`` of readings (the filter's transient). A gap longer than
``max_gap_s`` resets the estimator (the reading after the gap starts afresh, counted in
``resets``); a reading whose stamp does not increase is dropped (counted in ``rejected``).

Readings are anything with ``stamp_s`` (s), ``left_ticks`` and ``right_ticks`` (cumulative
ints): ``EncoderReading`` here, ``sim.ugv.EncoderReading``, ``common.messages.WheelEncoderTicks``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Iterable, Protocol, Sequence

import numpy as np
from pydantic import Field, model_validator
from scipy import signal

from common.config import StrictModel, UGVConfig


ESTIMATOR_RMSE_BOUNDS: dict[str, float] = {"v_x": 0.03, "a_x": 0.30, "omega_z": 0.04}
"""RMSE (m/s, m/s^2, rad/s) the tests hold this estimator to against the simulator's truth, at
50 Hz readings with configs/sim.yaml's encoder quantization and noise, under random commands
every 10 s across the whole UGV envelope (tests/ugv_agent/test_odometry.py states the set-up and
the measured values; tests/integration/test_ugv_loopback.py holds the live agent to them)."""


class OdometryConfig(StrictModel):
    """Estimator settings (the geometry comes from ``common.config.UGVConfig``)."""

    sample_rate_hz: float = Field(50.0, gt=0.0, le=10_000.0, description="nominal encoder reading rate the filters are designed for")
    accel_cutoff_hz: float = Field(5.0, gt=0.0, description="Butterworth cutoff of the a_x low-pass")
    accel_filter_order: int = Field(2, ge=1, le=8)
    speed_cutoff_hz: float | None = Field(None, gt=0.0, description="optional low-pass of v_x (None: raw)")
    yaw_rate_cutoff_hz: float | None = Field(8.0, gt=0.0, description="optional low-pass of omega_z (None: raw)")
    rate_filter_order: int = Field(2, ge=1, le=8, description="order of the v_x / omega_z low-passes")
    accel_warmup_s: float = Field(0.5, ge=0.0, le=60.0, description="a_x invalid for this long after a (re)start")
    max_gap_s: float = Field(0.2, gt=0.0, le=60.0, description="a longer gap between readings resets the estimator")

    @model_validator(mode="after")
    def _below_nyquist(self) -> "OdometryConfig":
        nyquist = 0.5 * self.sample_rate_hz
        for name in ("accel_cutoff_hz", "speed_cutoff_hz", "yaw_rate_cutoff_hz"):
            fc = getattr(self, name)
            if fc is not None and fc >= nyquist:
                raise ValueError(f"{name} ({fc} Hz) must be below the Nyquist rate {nyquist} Hz")
        return self


class TickReading(Protocol):
    stamp_s: float
    left_ticks: int
    right_ticks: int


@dataclass(frozen=True)
class EncoderReading:
    """Cumulative wheel-encoder counts at stamp_s (s, wall clock of the reading's arrival or
    sampling). Positive ticks = forward wheel rotation."""

    stamp_s: float
    left_ticks: int
    right_ticks: int


@dataclass(frozen=True)
class MotionEstimate:
    """v_x (m/s), a_x (m/s^2), omega_z (rad/s) in N at stamp_s (s), with validity flags."""

    stamp_s: float
    v_x: float
    a_x: float
    omega_z: float
    v_x_valid: bool
    a_x_valid: bool
    omega_z_valid: bool

    @property
    def valid(self) -> bool:
        return self.v_x_valid and self.a_x_valid and self.omega_z_valid


class SOSFilter:
    """A causal IIR filter in second-order sections, one sample at a time (scipy ``sosfilt``
    semantics, transposed direct form II), with its state."""

    def __init__(self, sos: np.ndarray):
        sos = np.asarray(sos, dtype=float)
        if sos.ndim != 2 or sos.shape[1] != 6:
            raise ValueError(f"sos must have shape (n_sections, 6), got {sos.shape}")
        self._sos = [tuple(float(c) for c in row) for row in sos]
        self._zi_unit = signal.sosfilt_zi(sos)  # (n_sections, 2) steady state for a unit input
        self._z = [[0.0, 0.0] for _ in self._sos]

    def reset(self, x0: float = 0.0) -> None:
        """State of a filter that has seen the constant input x0 forever (output x0)."""
        self._z = [[float(a) * x0, float(b) * x0] for a, b in self._zi_unit]

    def step(self, x: float) -> float:
        for (b0, b1, b2, _a0, a1, a2), z in zip(self._sos, self._z):
            y = b0 * x + z[0]
            z[0] = b1 * x - a1 * y + z[1]
            z[1] = b2 * x - a2 * y
            x = y
        return x


def butter_sos(order: int, cutoff_hz: float, fs_hz: float) -> np.ndarray:
    """Butterworth low-pass in second-order sections (scipy.signal.butter)."""
    return signal.butter(order, cutoff_hz, btype="low", fs=fs_hz, output="sos")


class DiffDriveOdometry:
    """Live estimator: ``update(reading) -> MotionEstimate`` for each new reading, in order."""

    def __init__(self, ugv: UGVConfig, cfg: OdometryConfig | None = None):
        self.ugv = ugv
        self.cfg = cfg or OdometryConfig()
        self.m_per_tick = 2.0 * math.pi * ugv.wheel_radius_m / ugv.encoder_ticks_per_rev
        c = self.cfg
        self._accel_lp = SOSFilter(butter_sos(c.accel_filter_order, c.accel_cutoff_hz, c.sample_rate_hz))
        lp = lambda fc: None if fc is None else SOSFilter(butter_sos(c.rate_filter_order, fc, c.sample_rate_hz))  # noqa: E731
        self._v_lp, self._w_lp = lp(c.speed_cutoff_hz), lp(c.yaw_rate_cutoff_hz)
        self.resets = 0  # gaps and stamp errors that restarted the estimator
        self.rejected = 0  # readings with a non-increasing stamp
        self.updates = 0
        self._prev: TickReading | None = None
        self.reset()

    def reset(self) -> None:
        """Forget the past; the next reading starts afresh (all flags invalid)."""
        self._prev = None
        self._v_prev: float | None = None
        self._t_start: float | None = None
        self.last = MotionEstimate(float("nan"), 0.0, 0.0, 0.0, False, False, False)

    def update(self, reading: TickReading) -> MotionEstimate:
        """Fold in one reading (stamp s, cumulative ticks); returns the estimate at its stamp."""
        t = float(reading.stamp_s)
        prev = self._prev
        if prev is not None:
            dt = t - float(prev.stamp_s)
            if dt <= 0.0:
                self.rejected += 1
                return self.last
            if dt > self.cfg.max_gap_s:
                self.resets += 1
                self.reset()
                prev = None
        self._prev = reading
        self.updates += 1
        if prev is None:
            self._t_start = t
            self.last = MotionEstimate(t, 0.0, 0.0, 0.0, False, False, False)
            return self.last
        s = self.m_per_tick
        v_l = s * (int(reading.left_ticks) - int(prev.left_ticks)) / dt
        v_r = s * (int(reading.right_ticks) - int(prev.right_ticks)) / dt
        v_x = 0.5 * (v_l + v_r)
        w_z = (v_r - v_l) / self.ugv.track_width_m
        if self._v_prev is None:  # first velocity: start the filters in steady state
            self._accel_lp.reset(0.0)
            if self._v_lp is not None:
                self._v_lp.reset(v_x)
            if self._w_lp is not None:
                self._w_lp.reset(w_z)
            a_raw = 0.0
        else:
            a_raw = (v_x - self._v_prev) / dt
        self._v_prev = v_x
        a_x = self._accel_lp.step(a_raw)
        if self._v_lp is not None:
            v_x = self._v_lp.step(v_x)
        if self._w_lp is not None:
            w_z = self._w_lp.step(w_z)
        warm = t - self._t_start >= self.cfg.accel_warmup_s
        self.last = MotionEstimate(t, v_x, a_x, w_z, True, warm, True)
        return self.last


@dataclass(frozen=True)
class MotionLog:
    """Estimates over a tick log: arrays (n,) of stamp_s (s), v_x (m/s), a_x (m/s^2),
    omega_z (rad/s) and the validity flags (bool); ``valid`` = all three flags."""

    stamp_s: np.ndarray
    v_x: np.ndarray
    a_x: np.ndarray
    omega_z: np.ndarray
    v_x_valid: np.ndarray
    a_x_valid: np.ndarray
    omega_z_valid: np.ndarray

    @property
    def valid(self) -> np.ndarray:
        return self.v_x_valid & self.a_x_valid & self.omega_z_valid

    def __len__(self) -> int:
        return int(self.stamp_s.shape[0])


def estimate_log(
    readings: Iterable[TickReading] | None = None,
    ugv: UGVConfig | None = None,
    cfg: OdometryConfig | None = None,
    *,
    stamp_s: Sequence[float] | np.ndarray | None = None,
    left_ticks: Sequence[int] | np.ndarray | None = None,
    right_ticks: Sequence[int] | np.ndarray | None = None,
) -> MotionLog:
    """Run ``DiffDriveOdometry`` over a whole tick log (oldest first), exactly as live.

    Give either ``readings`` or the three arrays (n,) ``stamp_s`` (s), ``left_ticks``,
    ``right_ticks`` (cumulative counts). Returns one estimate per reading.
    """
    if ugv is None:
        raise ValueError("estimate_log needs the UGV geometry (common.config.UGVConfig)")
    if readings is None:
        if stamp_s is None or left_ticks is None or right_ticks is None:
            raise ValueError("give readings or all of stamp_s, left_ticks, right_ticks")
        t, lt, rt = (np.asarray(a).ravel() for a in (stamp_s, left_ticks, right_ticks))
        if not (t.shape == lt.shape == rt.shape):
            raise ValueError(f"stamp_s {t.shape}, left_ticks {lt.shape}, right_ticks {rt.shape} must match")
        readings = [EncoderReading(float(a), int(b), int(c)) for a, b, c in zip(t, lt, rt)]
    odo = DiffDriveOdometry(ugv, cfg)
    rows = [odo.update(r) for r in readings]
    col = lambda name, dtype=float: np.array([getattr(e, name) for e in rows], dtype=dtype)  # noqa: E731
    return MotionLog(
        col("stamp_s"), col("v_x"), col("a_x"), col("omega_z"),
        col("v_x_valid", bool), col("a_x_valid", bool), col("omega_z_valid", bool),
    )
