"""Predictor by name: 'zoh' (this issue); 'tcn' arrives in its own issue through the same interface."""

from __future__ import annotations

from uav_agent.prediction.base import TargetMotionPredictor
from uav_agent.prediction.zoh import ZOHPredictor

PREDICTORS = ("zoh",)


def make_predictor(name: str = "zoh", horizon: int = 20, dt_s: float = 0.1, **kwargs) -> TargetMotionPredictor:
    if name == "zoh":
        return ZOHPredictor(horizon, dt_s, **kwargs)
    if name == "tcn":
        raise NotImplementedError("the TCN predictor is not part of this release (issue: TCN predictor)")
    raise ValueError(f"unknown predictor {name!r}; expected one of {PREDICTORS}")
