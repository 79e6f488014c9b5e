"""Offset-free MPC: an estimate of the UAV's unmodelled acceleration, fed to the prediction.

f_Psi has no aerodynamic drag, no wind and takes the commanded thrust as delivered, so a UAV that
follows a UGV at speed flies behind its reference: the MPC tilts for zero acceleration while
drag decelerates the UAV, and only the position error's cost makes up for it (in the rotorpy
closed loop ~0.1 m of lag per m/s of UGV speed, ~1 m at 8-12 m/s). The observer estimates that
acceleration d_N (3, m/s^2, in N) from the measured relative velocity against the model's:

    r_k = (v_k - v_{k-1}) / dt - mean(f_v(x_{k-1}, u_{k-1}, psi_{k-1}), f_v(x_k, u_{k-1}, psi_{k-1}))
    d_k = d_{k-1} + (dt / tau) (r_k - d_{k-1}),   |d| <= max_m_s2 (per axis)

(a first-order low-pass of the velocity residual: its noise is ~sigma_v / tau, not sigma_v / dt;
tau 3 s by default, ``DisturbanceSettings``).
In f_Psi a UAV acceleration enters exactly as the target's acceleration with the opposite sign
(v_dot = ... + R_N_B T - a_N), so the controller passes Psi with a_N - d over the horizon: the
model is unchanged, and the envelope's world-acceleration rows then bound the UAV's acceleration
with the disturbance in it (thrust plus drag), which is what the UAV does. d also takes up what
the target-motion forecast gets wrong; tau makes it follow the slow part only.

The estimate is held (not updated) while the target is unseen (the state is then a prediction)
and across a gap between steps longer than ``max_gap_s`` (an overrun on a loaded machine: a
velocity difference over it says little); a non-finite input or ``reset`` forgets it.
"""

from __future__ import annotations

import numpy as np

from common.model import IP_A, IX_V, NP, ActivePerceptionModel, ModelParams


class DisturbanceObserver:
    """``update(t_s, x (13,), visible) -> d_N (3,)`` after ``applied(u (5,), psi0 (6,))`` gave the
    previous step's command and target motion; ``apply(psi (H, 6)) -> psi`` with a_N - d."""

    def __init__(self, params: ModelParams, dt_s: float, time_constant_s: float, max_m_s2: float, max_gap_s: float):
        # f at both ends of the step in one CasADi call (two calls cost ~2x: the call overhead dominates)
        self._f_ends = ActivePerceptionModel(params, dt_s).f.map(2)
        self.time_constant_s = float(time_constant_s)
        self.max_m_s2 = float(max_m_s2)
        self.max_gap_s = float(max_gap_s)
        self.d_N = np.zeros(3)
        self._prev: tuple[float, np.ndarray] | None = None  # (t_s, x) of the last step
        self._applied: tuple[np.ndarray, np.ndarray] | None = None  # (u, psi0) applied after it

    def reset(self) -> None:
        self.d_N = np.zeros(3)
        self._prev = None
        self._applied = None

    def update(self, t_s: float, x: np.ndarray, visible: bool) -> np.ndarray:
        """The estimate after the measured state x at t_s (s)."""
        x = np.asarray(x, dtype=float)
        if not np.all(np.isfinite(x)):
            self.reset()
            return self.d_N
        prev, applied = self._prev, self._applied
        self._prev, self._applied = (float(t_s), x.copy()), None
        if prev is None or applied is None:
            return self.d_N
        dt = float(t_s) - prev[0]
        if not (0.0 < dt <= self.max_gap_s and visible):
            return self.d_N
        u, psi0 = applied
        v_dot = np.asarray(self._f_ends(np.column_stack([prev[1], x]), u, psi0))[IX_V]  # (3, 2)
        model = 0.5 * (v_dot[:, 0] + v_dot[:, 1])
        r = (x[IX_V] - prev[1][IX_V]) / dt - model
        if not np.all(np.isfinite(r)):
            return self.d_N
        alpha = min(dt / self.time_constant_s, 1.0)
        self.d_N = np.clip(self.d_N + alpha * (r - self.d_N), -self.max_m_s2, self.max_m_s2)
        return self.d_N

    def applied(self, u: np.ndarray, psi0: np.ndarray) -> None:
        """The command (5,) and the target's motion (6,, without the estimate: the residual is
        against the uncompensated model) of the step after the last ``update``."""
        u, psi0 = np.asarray(u, dtype=float), np.asarray(psi0, dtype=float)
        if u.shape == (5,) and psi0.shape == (NP,) and np.all(np.isfinite(u)) and np.all(np.isfinite(psi0)):
            self._applied = (u.copy(), psi0.copy())

    def apply(self, psi: np.ndarray) -> np.ndarray:
        """Psi (H, 6) with the UAV's estimated acceleration moved into a_N (a copy)."""
        out = np.array(psi, dtype=float)
        out[:, IP_A] -= self.d_N
        return out
