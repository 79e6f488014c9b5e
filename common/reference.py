"""Reference relative trajectories p_ref(t), v_ref(t) of B in N (m, m/s).

Used by the controllers (horizon references) and by the metrics (tracking error). The config
specs (``CircleSpec``, ``Figure8Spec``: a scenario's or the UAV agent's ``reference:`` section)
build them.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Annotated, Literal, Protocol, Union

import numpy as np
from pydantic import Field, model_validator

from common.config import StrictModel

FIGURE8_SCALES_M = {"small": 1.0, "medium": 2.0, "large": 3.0}


def _columns(x, y, z) -> np.ndarray:
    """(K, 3) with columns x, y, z ((K,) arrays or scalars): np.stack(axis=1)'s array, built
    without its per-call overhead (the controllers sample a horizon every step)."""
    out = np.empty((np.shape(x)[0], 3))
    out[:, 0], out[:, 1], out[:, 2] = x, y, z
    return out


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
        ca, sa = np.cos(a), np.sin(a)
        return _columns(r * ca, r * sa, self.height_m), _columns(-r * w * sa, r * w * ca, 0.0)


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
        return _columns(x, y, z), _columns(dx, dy, dz)


# ------------------------------------------------------------------ config specs


class CircleSpec(StrictModel):
    """Counter-clockwise circle of B around N's z axis."""

    kind: Literal["circle"]
    radius_m: float = Field(1.0, gt=0.0)
    rate_rad_s: float = 0.5
    height_m: float = Field(2.0, gt=0.0)
    phase_rad: float = 0.0

    def build(self) -> CircleReference:
        return CircleReference(self.radius_m, self.rate_rad_s, self.height_m, self.phase_rad)


class Figure8Spec(StrictModel):
    """Standard or eccentric figure-8 (``common.reference.Figure8Reference``). Give either
    ``scale`` (small/medium/large = A 1/2/3 m, the paper's) or ``amplitude_m``."""

    kind: Literal["figure8"]
    shape: Literal["standard", "eccentric"] = "standard"
    scale: Literal["small", "medium", "large"] | None = None
    amplitude_m: float | None = Field(None, gt=0.0)
    rate_rad_s: float = 0.5
    height_m: float = Field(2.0, gt=0.0)

    @model_validator(mode="after")
    def _one_size(self) -> "Figure8Spec":
        if (self.scale is None) == (self.amplitude_m is None):
            raise ValueError("give exactly one of scale or amplitude_m")
        return self

    @property
    def amplitude(self) -> float:
        return FIGURE8_SCALES_M[self.scale] if self.scale is not None else float(self.amplitude_m)

    def build(self) -> Figure8Reference:
        return Figure8Reference(self.amplitude, self.rate_rad_s, self.height_m, eccentric=self.shape == "eccentric")


ReferenceSpec = Annotated[Union[CircleSpec, Figure8Spec], Field(discriminator="kind")]
