"""The contract between the plant (sim or robot) and a controller, shared by every method.

A controller is called at a fixed rate with an ``Observation`` and returns a ``Command``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol

import numpy as np


@dataclass(frozen=True)
class UGVMotion:
    """Latest UGV motion estimate: speed v_x (m/s), a_x (m/s^2), yaw rate omega_z (rad/s) in N."""

    stamp_s: float
    v_x: float
    a_x: float
    omega_z: float


@dataclass(frozen=True)
class Observation:
    """What a controller receives each cycle.

    x_rel: (13,) measured (or estimated) relative state in the layout of ``common.model``
    (p_B_in_N, v_B_in_N, q_N_B wxyz, u_I px, v_I px, gimbal_angle rad). When ``target_visible``
    is False, u_I and v_I hold the last seen values (or the estimate's projection).
    ugv_history: recent UGV motion samples, oldest first (50 Hz). time_since_seen_s: how long the
    target has been unseen (s; 0 while visible, inf if never seen).
    """

    t_s: float
    x_rel: np.ndarray
    target_visible: bool
    ugv_history: tuple[UGVMotion, ...]
    time_since_seen_s: float = 0.0


@dataclass(frozen=True)
class Command:
    """Mass-normalized collective thrust T (m/s^2) along +z_B, body rates Omega_B (3,) rad/s in B,
    gimbal rate theta_dot (rad/s). ``status`` says how it was obtained (e.g. 'ok', 'fallback_shift')."""

    thrust_m_s2: float
    omega_B: np.ndarray
    gimbal_rate: float
    status: str = "ok"
    info: dict = field(default_factory=dict)


class Controller(Protocol):
    name: str

    def reset(self, t_s: float) -> None: ...

    def step(self, obs: Observation) -> Command: ...
