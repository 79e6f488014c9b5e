"""Reference relative trajectories p_ref(t), v_ref(t) of B in N (m, m/s).

Used by the controllers (horizon references) and by the metrics (tracking error).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np


class Reference(Protocol):
    def sample(self, t_s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Positions (K, 3) and velocities (K, 3) at times t_s (K,)."""
        ...


@dataclass(frozen=True)
class CircleReference:
    """Circle of radius_m around N's z axis at height_m, angular rate rate_rad_s (counter-clockwise)."""

    radius_m: float
    rate_rad_s: float
    height_m: float
    phase_rad: float = 0.0

    def sample(self, t_s):
        t = np.atleast_1d(np.asarray(t_s, dtype=float))
        a = self.phase_rad + self.rate_rad_s * t
        r, w = self.radius_m, self.rate_rad_s
        p = np.stack([r * np.cos(a), r * np.sin(a), np.full_like(a, self.height_m)], axis=1)
        v = np.stack([-r * w * np.sin(a), r * w * np.cos(a), np.zeros_like(a)], axis=1)
        return p, v


@dataclass(frozen=True)
class Figure8Reference:
    """Figure-8 (lemniscate of Gerono) of amplitude_m in N's x-y plane at height_m.

    standard: x = A sin(w t), y = A sin(w t) cos(w t) (two equal lobes).
    eccentric: the same curve with one lobe stretched by ``eccentricity`` and shifted so the
    crossing stays over N, and a vertical oscillation of ``dz_frac * A`` (an asymmetric 8).
    """

    amplitude_m: float
    rate_rad_s: float
    height_m: float
    eccentric: bool = False
    eccentricity: float = 1.6
    dz_frac: float = 0.15

    def sample(self, t_s):
        t = np.atleast_1d(np.asarray(t_s, dtype=float))
        A, w = self.amplitude_m, self.rate_rad_s
        s, c = np.sin(w * t), np.cos(w * t)
        x = A * s
        dx = A * w * c
        y = A * s * c
        dy = A * w * (c * c - s * s)
        z = np.full_like(t, self.height_m)
        dz = np.zeros_like(t)
        if self.eccentric:
            # stretch the x > 0 lobe: smooth scale k(s) = 1 + (e-1) * (1 + s)/2 on x
            e = self.eccentricity
            k = 1.0 + (e - 1.0) * 0.5 * (1.0 + s)
            dk = (e - 1.0) * 0.5 * w * c
            x, dx = k * A * s, dk * A * s + k * dx
            z = z + self.dz_frac * A * np.sin(2 * w * t)
            dz = self.dz_frac * A * 2 * w * np.cos(2 * w * t)
        return np.stack([x, y, z], axis=1), np.stack([dx, dy, dz], axis=1)
