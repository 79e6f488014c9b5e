"""Target-motion predictors: recent UGV motion -> Psi_0..Psi_{H-1} at the MPC step times.

``make_predictor('zoh' | 'tcn')`` builds one; the TCN (``tcn.TCNPredictor``) imports torch only
when it is built. See ``uav_agent/prediction/README.md``.
"""

from uav_agent.prediction.base import TargetMotionPredictor
from uav_agent.prediction.factory import PREDICTORS, make_predictor
from uav_agent.prediction.zoh import ZOHPredictor

__all__ = ["PREDICTORS", "TargetMotionPredictor", "ZOHPredictor", "make_predictor"]
