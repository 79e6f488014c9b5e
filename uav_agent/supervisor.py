"""The agent's health state: nominal -> degraded -> failsafe, from its inputs' ages and the MPC.

Pure: ``assess(inputs, cfg) -> Assessment``; ``Supervisor`` keeps the current mode and reports each
change once (for the log, the status message, Rerun and the HEARTBEAT's system status).

- degraded: UGV motion older than ``ugv_stale_s`` (the predictor holds its last forecast); the
  target unseen longer than ``target_lost_s`` (the agent holds its relative position and the MPC
  keeps the camera on the predicted target); the MPC answering with its shifted previous plan.
- failsafe: the flight-controller link lost; the target unseen longer than
  ``target_lost_failsafe_s``; the MPC in hover fallback longer than ``mpc_failure_failsafe_s``;
  no relative state for longer than ``no_state_failsafe_s`` while flying. The agent then lands
  (or, with the link lost, stops streaming so the autopilot's offboard-loss failsafe acts).
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass

from uav_agent.config import FailsafeConfig


class Mode(str, enum.Enum):
    NOMINAL = "nominal"
    DEGRADED = "degraded"
    FAILSAFE = "failsafe"


@dataclass(frozen=True)
class SupervisorInputs:
    """Ages (s; inf = never) and states the assessment reads. ``flying``: the agent streams
    setpoints (or should)."""

    ugv_age_s: float
    time_since_seen_s: float
    mpc_status: str
    mpc_failure_s: float
    no_state_s: float
    fc_link_alive: bool
    flying: bool


@dataclass(frozen=True)
class Assessment:
    mode: Mode
    reasons: tuple[str, ...]

    @property
    def text(self) -> str:
        return ", ".join(self.reasons) if self.reasons else "all inputs valid"


def assess(x: SupervisorInputs, cfg: FailsafeConfig) -> Assessment:
    """The mode for these inputs (see the module docstring); reasons name each failing input."""
    failsafe, degraded = [], []
    if not x.fc_link_alive:
        (failsafe if x.flying else degraded).append("flight-controller link lost")
    if x.flying and math.isfinite(x.time_since_seen_s) and x.time_since_seen_s > cfg.target_lost_failsafe_s:
        failsafe.append(f"target unseen {x.time_since_seen_s:.1f} s")
    elif x.time_since_seen_s > cfg.target_lost_s:
        degraded.append(f"target unseen {min(x.time_since_seen_s, 1e9):.1f} s")
    if x.mpc_failure_s > cfg.mpc_failure_failsafe_s:
        failsafe.append(f"MPC failing {x.mpc_failure_s:.1f} s")
    elif x.mpc_status not in ("ok", ""):
        degraded.append(f"MPC {x.mpc_status}")
    if x.flying and x.no_state_s > cfg.no_state_failsafe_s:
        failsafe.append(f"no relative state {x.no_state_s:.1f} s")
    if x.ugv_age_s > cfg.ugv_stale_s:
        degraded.append(f"UGV motion stale {min(x.ugv_age_s, 1e9):.2f} s")
    if failsafe:
        return Assessment(Mode.FAILSAFE, tuple(failsafe + degraded))
    if degraded:
        return Assessment(Mode.DEGRADED, tuple(degraded))
    return Assessment(Mode.NOMINAL, ())


class Supervisor:
    """The current mode; ``update`` returns the new Assessment when the mode or its reasons'
    kinds changed (else None). A failsafe latches until ``reset``: a UAV that started landing
    keeps landing. Before the flight (``flying`` False) nothing latches: a link not heard yet or a
    target not seen yet is a degraded state the flight sequence waits out."""

    def __init__(self, cfg: FailsafeConfig):
        self.cfg = cfg
        self.current = Assessment(Mode.NOMINAL, ())
        self.changes = 0
        self._kinds: tuple[str, ...] = ()
        self._latched = False

    def update(self, inputs: SupervisorInputs) -> Assessment | None:
        a = assess(inputs, self.cfg)
        if self._latched and a.mode is not Mode.FAILSAFE:
            a = Assessment(Mode.FAILSAFE, self.current.reasons)
        self._latched = self._latched or (a.mode is Mode.FAILSAFE and inputs.flying)
        kinds = tuple(r.split(" ")[0] for r in a.reasons)
        changed = a.mode is not self.current.mode or kinds != self._kinds
        self.current, self._kinds = a, kinds
        if changed:
            self.changes += 1
            return a
        return None

    def reset(self) -> None:
        self.current, self._kinds, self._latched = Assessment(Mode.NOMINAL, ()), (), False
