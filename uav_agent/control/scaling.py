"""Fixed scaling of the MPC's QP, computed once: each variable and row in its own unit.

z = D z_s (D: characteristic magnitude of each variable, ``QPLayout.var_unit``), each row is
multiplied by E = 1 / its unit (``QPLayout.row_unit``) and the cost by c. OSQP then runs on the
scaled QP with its own scaling off (OSQP redoes its Ruiz scaling on every matrix update, which
cost ~2/3 of the update here) and with a purely absolute tolerance (eps_rel 0), so a row's
tolerance is eps_abs * its unit: 1e-3 m of position, 1e-4 rad of gimbal angle, ~0.24 px of image
(normalized image coordinates, unit = focal length), 3e-3 m/s^2 of acceleration. An
equilibration computed from one nominal linearization (the earlier Ruiz scheme) made those
tolerances arbitrary (the image rows in pixels loosened the gimbal-angle rows to ~0.05 rad).

The cost factor c normalizes the tracking Hessian (states and controls: 1 / its mean diagonal in
scaled units, as OSQP's cost scaling does), so the scaled tracking terms are O(1).

Slacks are the exception to "own unit": a slack variable's unit is the violation whose L1 penalty
costs 1 in the scaled cost, 1 / (c l1), so its linear cost term is 1. In the row's own unit an
inactive slack's L1 coefficient would be c l1 unit ~ 100, and ADMM stalled at its iteration cap on
every step with any soft row (the old ``tilt_constraint``'s symptom). Its s >= 0 row keeps the
row's own unit, so the scaled row values stay O(1) even for a large violation (a 2000 px FOV
violation is 8, not c l1 2000 = 160) and OSQP's relative tolerance, which grows with the largest
scaled row value, stays meaningful.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from uav_agent.control.qp_layout import QPLayout

COST_SCALE_RANGE = (1e-4, 1e4)  # clip of c, as OSQP's own scaling (guards a zero Hessian)


@dataclass(frozen=True)
class Scaling:
    """D (nz,), E (m,), c; the per-entry factor D[col] * E[row] of the CSC data array ``DE``."""

    D: np.ndarray
    E: np.ndarray
    c: float
    DE: np.ndarray

    def dual_to_scaled(self) -> np.ndarray:
        """Factor y_s = y * factor (OSQP's duals of the scaled QP from the QP's own)."""
        return self.c / self.E


def unit_scaling(layout: QPLayout, P_diag: np.ndarray, slack_l1: np.ndarray) -> Scaling:
    """Scaling from the layout's units; P_diag (nz,) the unscaled Hessian diagonal, slack_l1
    (ns,) the L1 weights of the soft kinds (see the module docstring)."""
    D = layout.var_unit.astype(float).copy()
    E = 1.0 / layout.row_unit.astype(float)
    track = P_diag[:layout.oS] * D[:layout.oS] ** 2
    mean = float(np.mean(track[track > 0.0])) if np.any(track > 0.0) else 1.0
    c = float(np.clip(1.0 / mean, *COST_SCALE_RANGE))
    if layout.ns:
        D[layout.oS:] = np.tile(1.0 / (c * np.asarray(slack_l1, dtype=float)), layout.H)
    DE = D[layout.col_of_entry] * E[layout.A_indices]
    return Scaling(D=D, E=E, c=c, DE=DE)

