"""The relative-state estimator: the MPC's 13-state x from the tags, the gimbal and the autopilot.

``RelativeStateEstimator(cfg, vehicle)`` (an error-state EKF on ``common.model``'s f_Psi, see
``filter.py``), its output ``RelativeEstimate`` with ``EstimatorStatus`` and
``EstimatorCounters``, its configuration ``EstimatorConfig`` (``configs/estimator.yaml``).
"""

from uav_agent.estimation.config import EstimatorConfig, load_estimator_config
from uav_agent.estimation.filter import RelativeStateEstimator
from uav_agent.estimation.types import EstimatorCounters, EstimatorStatus, RelativeEstimate

__all__ = [
    "EstimatorConfig",
    "EstimatorCounters",
    "EstimatorStatus",
    "RelativeEstimate",
    "RelativeStateEstimator",
    "load_estimator_config",
]
