"""Target-motion predictors: recent UGV motion -> Psi_0..Psi_{H-1} at the MPC step times."""

from uav_agent.prediction.base import TargetMotionPredictor
from uav_agent.prediction.zoh import ZOHPredictor

__all__ = ["TargetMotionPredictor", "ZOHPredictor"]
