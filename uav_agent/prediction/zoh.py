"""Zero-order-hold predictor: the latest a_x and omega_z held over the horizon, v_x propagated.

This is the predictor the paper uses for every method in its comparison experiments, and the
trivial implementation that defines the predictor contract.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from common.interfaces import UGVMotion
from uav_agent.prediction.base import TargetMotionPredictor


class ZOHPredictor(TargetMotionPredictor):
    """Holds the latest sample. ``max_extrapolation_s`` caps how far v_x is carried forward from
    the sample's stamp to the query time (latency compensation, v_x += a_x * age)."""

    name = "zoh"

    def __init__(self, horizon: int = 20, dt_s: float = 0.1, max_extrapolation_s: float = 0.1):
        super().__init__(horizon, dt_s)
        self.max_extrapolation_s = float(max_extrapolation_s)

    def predict_primitives(self, history: Sequence[UGVMotion], t_s: float):
        last = history[-1]
        age = min(max(float(t_s) - last.stamp_s, 0.0), self.max_extrapolation_s)
        v_x0 = last.v_x + last.a_x * age
        H = self.horizon
        return v_x0, np.full(H, last.a_x), np.full(H, last.omega_z)
