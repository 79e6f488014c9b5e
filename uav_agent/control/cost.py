"""The MPC's cost: diagonal Gauss-Newton Hessian and linear terms (unscaled), from MPCConfig.

    sum_k |X_k - xref_k|_Q^2 + |U_k - u_hover|_R^2 + |X_H - xref_H|_Qf^2 + sum l1 S + quad S^2

in OSQP's form 1/2 z'Pz + q'z: P = 2 diag(Q.., R.., 0.., quad..), q = [-2 Q xref, -2 R u_hover,
0.., l1] (the auxiliary accelerations W are unweighted).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from common.config import GRAVITY_M_S2
from common.model import IX_Q, IX_THETA, IX_UI, IX_VI, NX
from uav_agent.control.config import MPCConfig
from uav_agent.control.qp_layout import SoftSpec

U_HOVER = np.array([GRAVITY_M_S2, 0.0, 0.0, 0.0, 0.0])
IX_QW, IX_QX, IX_QY, IX_QZ = IX_Q.start, IX_Q.start + 1, IX_Q.start + 2, IX_Q.start + 3


@dataclass(frozen=True)
class CostWeights:
    """Q_all (H+1, 13) with Q_final in the last row; R (5,); slack l1, quad (ns,); n_aux: the
    auxiliary variables per stage between U and S (unweighted)."""

    Q_all: np.ndarray
    R: np.ndarray
    slack_l1: np.ndarray
    slack_quad: np.ndarray
    n_aux: int = 0

    def P_diag(self) -> np.ndarray:
        """Unscaled Hessian diagonal (nz,)."""
        H = self.Q_all.shape[0] - 1
        return 2.0 * np.concatenate([self.Q_all.ravel(), np.tile(self.R, H), np.zeros(self.n_aux * H),
                                     np.tile(self.slack_quad, H)])


def cost_weights(cfg: MPCConfig, soft: list[SoftSpec], n_aux: int = 0) -> CostWeights:
    """The weights of ``cfg`` (image weights only with ``image_cost``, gimbal weights only with
    the gimbal in the MPC) for the soft kinds ``soft``; n_aux unweighted variables per stage."""
    H = cfg.horizon
    Q = np.zeros(NX)
    Q[0:3] = cfg.Q.position
    Q[3:6] = cfg.Q.velocity
    Q[IX_QX] = Q[IX_QY] = cfg.Q.tilt
    Q[IX_QW] = Q[IX_QZ] = cfg.Q.yaw
    if cfg.image_cost:
        Q[IX_UI], Q[IX_VI] = cfg.Q.image
    Q[IX_THETA] = cfg.Q.gimbal_angle if cfg.gimbal == "mpc" else 0.0
    R = np.array([cfg.R.thrust, *cfg.R.body_rate, cfg.R.gimbal_rate if cfg.gimbal == "mpc" else 0.0])
    Q_all = np.vstack([np.tile(Q, (H, 1)), cfg.terminal_scale * Q[None, :]])
    return CostWeights(Q_all, R, np.array([s.l1 for s in soft]), np.array([s.quad for s in soft]), n_aux)


def linear_term_factors(w: CostWeights) -> tuple[np.ndarray, np.ndarray]:
    """(factor on xref (H+1)*13, constant q of U, the auxiliaries and S): q_X = factor * xref.ravel()."""
    H = w.Q_all.shape[0] - 1
    q_x_factor = -2.0 * w.Q_all.ravel()
    q_rest = np.concatenate([-2.0 * np.tile(w.R * U_HOVER, H), np.zeros(w.n_aux * H), np.tile(w.slack_l1, H)])
    return q_x_factor, q_rest
