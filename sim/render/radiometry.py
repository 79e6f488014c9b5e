"""Exposure changes and sensor noise, in 8-bit DN.

``ExposureProcess``: the brightness gain over simulated time, gain(t) = gain * exp(drift + step):
drift an Ornstein-Uhlenbeck process in log units (exact discretisation over each frame
interval), step a level redrawn ~ N(0, step_sigma) at Poisson events. The rng is drawn in a
fixed order per frame (3 numbers), so a seed fixes the sequence whatever the frame times.

``SensorNoise``: sigma^2 = read^2 + shot * I per pixel of the gained image I (uint8); a pixel at
255 is saturated and carries none. The N(0, 1) field comes from a bank drawn once (bank_frames
frames) of which each frame takes a window at a random offset: i.i.d. within a frame at no cost
per frame (drawing 300 k normals costs ~3 ms, more than the rest of the frame).
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from sim.config import ExposureConfig, SensorNoiseConfig


class ExposureProcess:
    """gain(t_s) for non-decreasing times (a time going back restarts from the stationary state)."""

    def __init__(self, cfg: ExposureConfig, rng: np.random.Generator):
        self.cfg = cfg
        self.rng = rng
        self._t: float | None = None
        self.drift = 0.0
        self.step = 0.0

    def gain_at(self, t_s: float) -> float:
        c = self.cfg
        n, u, n2 = self.rng.standard_normal(), self.rng.uniform(), self.rng.standard_normal()
        if self._t is None or t_s < self._t:
            self.drift, self.step = c.drift_sigma * n, 0.0
        else:
            dt = t_s - self._t
            a = math.exp(-dt / c.drift_time_constant_s)
            self.drift = self.drift * a + c.drift_sigma * math.sqrt(max(0.0, 1.0 - a * a)) * n
            if u < 1.0 - math.exp(-c.step_rate_hz * dt):
                self.step = c.step_sigma * n2
        self._t = t_s
        return c.gain * math.exp(self.drift + self.step)


class SensorNoise:
    """Applies the gain, adds shot + read noise and quantises (rounding, clipping to 0..255)."""

    def __init__(self, cfg: SensorNoiseConfig, shape: tuple[int, int], rng: np.random.Generator):
        self.cfg = cfg
        self.rng = rng
        self.shape = shape
        h, w = shape
        self._n = h * w
        self.enabled = cfg.read_sigma_dn > 0.0 or cfg.shot_dn > 0.0
        self._bank = rng.standard_normal(cfg.bank_frames * self._n, dtype=np.float32) if self.enabled else None
        self._sig = np.empty(shape, np.float32)

    def apply(self, img: np.ndarray, gain: float = 1.0) -> np.ndarray:
        """img (H, W) uint8 scene -> a new uint8 frame: img * gain (clipped at 255, the sensor's
        full scale) plus the noise of that signal, rounded and clipped to 0..255."""
        if not self.enabled:
            lut = np.clip(np.rint(np.arange(256) * gain), 0, 255).astype(np.uint8)
            return cv2.LUT(img, lut)
        level = np.minimum(np.arange(256) * gain, 255.0)
        sigma = np.sqrt(self.cfg.read_sigma_dn**2 + self.cfg.shot_dn * level)
        sigma[level >= 255.0] = 0.0  # saturated
        off = int(self.rng.integers(0, self._bank.size - self._n + 1))
        n = self._bank[off : off + self._n].reshape(self.shape)
        cv2.LUT(img, sigma.astype(np.float32).reshape(1, 256), dst=self._sig)
        cv2.multiply(self._sig, n, dst=self._sig)
        return cv2.addWeighted(img, gain, self._sig, 1.0, 0.0, dtype=cv2.CV_8U)
