"""``make_predictor(name)``: the one place that turns a predictor name into a predictor.

Used by the experiments (``--predictor tcn|zoh``) and the agents' config. Importing this module
does not import torch; building a 'tcn' predictor does (once per process, to read the checkpoint).
"""

from __future__ import annotations

from pathlib import Path

from uav_agent.prediction.base import TargetMotionPredictor

PREDICTORS = ("zoh", "tcn")


def make_predictor(name: str = "zoh", horizon: int = 20, dt_s: float = 0.1,
                   model_path: str | Path | None = None, **kwargs) -> TargetMotionPredictor:
    """'zoh': ``ZOHPredictor``; 'tcn': ``TCNPredictor`` with ``model_path`` (default: the shipped
    model ``uav_agent/prediction/models/tcn_sim.pt``). horizon (steps) and dt_s (s) must match the
    MPC's (20, 0.1 s). ``kwargs`` go to the predictor's constructor (e.g. ``max_extrapolation_s``
    for 'zoh', ``backend`` for 'tcn')."""
    if name == "zoh":
        from uav_agent.prediction.zoh import ZOHPredictor

        if model_path is not None:
            raise ValueError("model_path is for the 'tcn' predictor")
        return ZOHPredictor(horizon, dt_s, **kwargs)
    if name == "tcn":
        from uav_agent.prediction.tcn import TCNPredictor

        return TCNPredictor(horizon, dt_s, model_path=model_path, **kwargs)
    raise ValueError(f"unknown predictor {name!r}; expected one of {PREDICTORS}")
