"""What the MPC commands when its QP fails: the previous plan shifted, then a levelling hover.

``FallbackPolicy`` counts consecutive failures: the first ``max_shift`` are answered by the
previous solution shifted by the elapsed time (it was feasible a moment ago and is still a
dynamically consistent plan), further ones (or a failure with no plan) by :func:`hover_command`,
after which the next step is a cold start.
"""

from __future__ import annotations

import numpy as np

from common.config import GRAVITY_M_S2
from common.mathutil import clamp
from common.rotations import parent_z_in_child
from uav_agent.control.limits import Bounds

HOVER_MIN_COS_TILT = 0.5  # thrust g / cos(tilt) is capped at 2 g (tilt beyond 60 deg)


def hover_command(q_N_B: np.ndarray, bounds: Bounds, level_gain: float) -> np.ndarray:
    """[T, Omega_B (3), theta_dot] (5,) that levels the UAV: body rates rotating z_B towards z_N
    (proportional, gain ``level_gain`` rad/s per unit sin(tilt), clipped to the rate limit, no
    yaw rate), thrust g / cos(tilt) clipped to the thrust box, gimbal still. q_N_B (wxyz) not
    finite or zero: the level hover [g, 0, 0, 0, 0]. Zero body rates alone would hold the tilt the
    UAV had when the QP failed and fly it away sideways while sinking."""
    u = np.array([GRAVITY_M_S2, 0.0, 0.0, 0.0, 0.0])
    q = np.asarray(q_N_B, dtype=float)
    nq = float(np.linalg.norm(q)) if np.isfinite(q).all() else 0.0
    if nq < 1e-6:
        return u
    ez_B = parent_z_in_child(q / nq)  # z_N in B; its z component is cos(tilt)
    # rotation axis taking z_B onto ez_B, in B: e3 x ez_B = (-ez_B[1], ez_B[0], 0)
    rate = bounds.rate_max
    u[1] = clamp(float(-level_gain * ez_B[1]), -rate, rate)
    u[2] = clamp(float(level_gain * ez_B[0]), -rate, rate)
    u[0] = clamp(float(GRAVITY_M_S2 / max(ez_B[2], HOVER_MIN_COS_TILT)), bounds.thrust_min, bounds.thrust_max)
    return u


class FallbackPolicy:
    """Consecutive-failure counter: ``on_failure(has_plan)`` -> 'shift' or 'hover'."""

    def __init__(self, max_shift: int):
        self.max_shift = int(max_shift)
        self.failures = 0

    def reset(self) -> None:
        self.failures = 0

    def on_success(self) -> None:
        self.failures = 0

    def on_failure(self, has_plan: bool) -> str:
        self.failures += 1
        if has_plan and self.failures <= self.max_shift:
            return "shift"
        return "hover"
