"""``make_predictor(name)``: the one place that turns a predictor name into a predictor.

Used by the experiments (``--predictor tcn|zoh``) and the agents' config. Importing this module
does not import torch; building a 'tcn' predictor does (once per process, to read the checkpoint).
"""

from __future__ import annotations

from pathlib import Path
from typing import Literal

from pydantic import Field, field_validator, model_validator

from common.config import REPO_ROOT, StrictModel, resolve_config_path
from uav_agent.prediction.base import TargetMotionPredictor

PREDICTORS = ("zoh", "tcn")


class PredictorChoice(StrictModel):
    """The ``predictor:`` section of an agent's config: which forecast of the UGV's motion the MPC
    gets. ``model``: a TCN checkpoint (absolute, or relative to the repository root); None = the
    shipped model. A missing checkpoint fails at start-up, naming the field."""

    kind: Literal["zoh", "tcn"] = Field("tcn", description="zoh: hold the latest a_x, omega_z; tcn: the learned forecast")
    model: str | None = Field(None, description="TCN checkpoint (default: the shipped model)")

    @field_validator("model")
    @classmethod
    def _model_exists(cls, v: str | None) -> str | None:
        if v is not None:
            resolve_config_path(v, REPO_ROOT, "predictor checkpoint")
        return v

    @model_validator(mode="after")
    def _model_needs_tcn(self) -> "PredictorChoice":
        if self.model is not None and self.kind != "tcn":
            raise ValueError("predictor.model is only used with kind: tcn")
        return self

    @property
    def model_path(self) -> Path | None:
        return None if self.model is None else resolve_config_path(self.model, REPO_ROOT, "predictor checkpoint")

    def build(self, horizon: int = 20, dt_s: float = 0.1, **kwargs) -> TargetMotionPredictor:
        """The predictor (``make_predictor``)."""
        return make_predictor(self.kind, horizon, dt_s, model_path=self.model_path, **kwargs)


def make_predictor(name: str = "zoh", horizon: int = 20, dt_s: float = 0.1,
                   model_path: str | Path | None = None, **kwargs) -> TargetMotionPredictor:
    """'zoh': ``ZOHPredictor``; 'tcn': ``TCNPredictor`` with ``model_path`` (default: the shipped
    model ``uav_agent/prediction/models/tcn_sim.npz``, its deployment file). horizon (steps) and dt_s (s) must match the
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
