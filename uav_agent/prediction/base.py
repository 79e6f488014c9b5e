"""The target-motion predictor interface.

A predictor turns the recent UGV motion history (``common.interfaces.UGVMotion`` samples, oldest
first, ~50 Hz) into the target-motion parameters Psi_k = [a_N (3), Omega_N (3)] (expressed in N)
at the MPC step times t + k dt, k = 0..H-1, shape (H, 6). Subclasses predict the two UGV
primitives a_x(t + k dt) and omega_z(t + k dt); the conversion to Psi (with v_x propagated by a_x)
is ``common.model.target_motion_sequence``, shared by every predictor (ZOH now, TCN later).
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Sequence

import numpy as np

from common.interfaces import UGVMotion
from common.model import NP, target_motion_sequence


class TargetMotionPredictor(ABC):
    """Base class. ``predict(history, t_s) -> (H, 6)``; ``horizon`` H and ``dt_s`` fixed at init."""

    name = "base"

    def __init__(self, horizon: int, dt_s: float):
        if horizon < 1 or dt_s <= 0:
            raise ValueError("horizon must be >= 1 and dt_s > 0")
        self.horizon = int(horizon)
        self.dt_s = float(dt_s)

    def reset(self) -> None:
        """Forget internal state (buffers, filters). Stateless predictors need nothing."""

    @abstractmethod
    def predict_primitives(
        self, history: Sequence[UGVMotion], t_s: float
    ) -> tuple[float, np.ndarray, np.ndarray]:
        """(v_x at t_s (m/s), a_x (H,) m/s^2, omega_z (H,) rad/s) at t_s + k dt, k = 0..H-1."""

    def predict(self, history: Sequence[UGVMotion], t_s: float) -> np.ndarray:
        """Psi_0..Psi_{H-1} (H, 6) at t_s + k dt. An empty history means a target at rest."""
        if len(history) == 0:
            return np.zeros((self.horizon, NP))
        v_x0, a_x, omega_z = self.predict_primitives(history, t_s)
        a_x = np.asarray(a_x, dtype=float)
        omega_z = np.asarray(omega_z, dtype=float)
        if a_x.shape != (self.horizon,) or omega_z.shape != (self.horizon,):
            raise ValueError(f"{self.name}: primitives must have shape ({self.horizon},)")
        return target_motion_sequence(float(v_x0), a_x, omega_z, self.dt_s)
