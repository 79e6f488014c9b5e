"""PX4's commander rules for the simulated vehicle: flight modes, arming, the offboard failsafe.

Pure logic on the simulator's clock (``now`` in s); the vehicle feeds it the landed state and the
navigator's "takeoff done", and asks it for the current mode. Mapped from PX4-Autopilot:

- Mode changes (``Commander.cpp`` VEHICLE_CMD_DO_SET_MODE, ``UserModeIntention::change``): always
  allowed while disarmed; while armed only if the mode can run, else TEMPORARILY_REJECTED. OFFBOARD
  can run only while offboard setpoints are fresh (``offboardCheck.cpp``: the last
  offboard_control_mode younger than COM_OF_LOSS_T; every valid SET_ATTITUDE_TARGET /
  SET_POSITION_TARGET_LOCAL_NED refreshes it, in any mode). AUTO.LAND is always allowed (forced).
  Modes that need sticks (MANUAL, STABILIZED, ACRO) cannot run in the simulator (no RC); POSCTL /
  ALTCTL fly with centred sticks (hold). Never out of TERMINATION.
- Arming (VEHICLE_CMD_COMPONENT_ARM_DISARM; TEMPORARILY_REJECTED when denied; param2 21196 forces):
  the vehicle must be landed and the intended mode able to run and not one that prevents arming
  (LAND, RTL, TERMINATION). Disarming in the air needs force. Auto-disarm: COM_DISARM_LAND s after
  landing, COM_DISARM_PRFLT s after arming without taking off (<= 0 disables either).
- Takeoff (VEHICLE_CMD_NAV_TAKEOFF) switches to AUTO.TAKEOFF (accepted disarmed too: it flies once
  armed); when the navigator reaches the altitude PX4 switches to AUTO.LOITER. Land: AUTO.LAND.
- Offboard loss (``failsafe.cpp`` checkStateAndMode + ``fromOffboardLossActParam``; the framework's
  COM_FAIL_ACT_T delay): while OFFBOARD is intended, armed, and the setpoints are older than
  COM_OF_LOSS_T, COM_OBL_RC_ACT selects 0 POSCTL, 1 ALTCTL (both immediate, holding here),
  2 STABILIZED (flown as ALTCTL: no sticks here), 5 AUTO.LOITER (hold), or a delayed action —
  3 RTL, 4 LAND, 6 TERMINATION, 7 disarm — preceded by COM_FAIL_ACT_T s in AUTO.LOITER. The intended
  mode becomes the action's, so the vehicle does not return to OFFBOARD by itself when setpoints
  resume (PX4 clears the action on a mode change); the agent must request OFFBOARD again.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from typing import Callable

from uav_agent.mavlink import px4
from uav_agent.mavlink.px4 import MavResult, Px4Mode

log = logging.getLogger(__name__)

NEEDS_STICKS = {px4.MainMode.MANUAL, px4.MainMode.STABILIZED, px4.MainMode.ACRO, px4.MainMode.RATTITUDE}
PREVENTS_ARMING = {px4.AUTO_LAND, px4.AUTO_RTL, px4.TERMINATION}
SUPPORTED = {px4.OFFBOARD, px4.POSCTL, px4.ALTCTL, px4.STABILIZED, px4.MANUAL, px4.Px4Mode(px4.MainMode.ACRO),
             px4.AUTO_TAKEOFF, px4.AUTO_LOITER, px4.AUTO_LAND, px4.AUTO_RTL, px4.TERMINATION}
# COM_OBL_RC_ACT -> (action mode, delayed by COM_FAIL_ACT_T)
OFFBOARD_LOSS_ACTIONS: dict[int, tuple[Px4Mode | None, bool]] = {
    0: (px4.POSCTL, False),
    1: (px4.ALTCTL, False),
    2: (px4.ALTCTL, False),  # STABILIZED needs sticks: flown as ALTCTL in the simulator
    3: (px4.AUTO_RTL, True),
    4: (px4.AUTO_LAND, True),
    5: (px4.AUTO_LOITER, False),
    6: (px4.TERMINATION, True),
    7: (None, True),  # disarm
}


@dataclass
class Failsafe:
    """An active offboard-loss action: hold in AUTO.LOITER until ``act_at_s``, then ``mode`` (None = disarm)."""

    mode: Px4Mode | None
    started_s: float
    act_at_s: float


class Commander:
    """Modes and arming (module docstring). ``param(name)`` reads the vehicle's parameters."""

    def __init__(self, param: Callable[[str], float], initial_mode: Px4Mode = px4.POSCTL):
        self.param = param
        self.armed = False
        self.user_mode = initial_mode
        self.nav_after_disarm = initial_mode
        self.failsafe: Failsafe | None = None
        self.last_setpoint_s: float | None = None
        self.landed = True
        self._landed_since_s: float | None = 0.0
        self._armed_at_s = 0.0
        self._flew = False  # in the air since arming
        self.events: list[str] = []

    # ---------------------------------------------------------------- state
    @property
    def mode(self) -> Px4Mode:
        """The mode flown now (PX4's nav_state): the failsafe's, else the intended one."""
        fs = self.failsafe
        if fs is not None:
            return px4.AUTO_LOITER if fs.mode is None or self._delay_pending else fs.mode
        return self.user_mode

    _delay_pending = False

    def offboard_signal(self, now: float) -> bool:
        """Offboard setpoints fresh (PX4 offboardCheck: younger than COM_OF_LOSS_T)."""
        return self.last_setpoint_s is not None and now - self.last_setpoint_s < float(self.param("COM_OF_LOSS_T"))

    def setpoint_received(self, now: float) -> None:
        self.last_setpoint_s = now

    def _event(self, text: str) -> None:
        self.events.append(text)
        log.info("vehicle: %s", text)

    def can_run(self, mode: Px4Mode, now: float) -> bool:
        if mode.main in NEEDS_STICKS:
            return False
        if mode == px4.OFFBOARD:
            return self.offboard_signal(now)
        return mode in SUPPORTED

    # ---------------------------------------------------------------- commands
    def set_mode(self, mode: Px4Mode, now: float) -> MavResult:
        if mode not in SUPPORTED:
            return MavResult.TEMPORARILY_REJECTED  # e.g. AUTO.MISSION without a mission
        if self.mode == px4.TERMINATION:
            return MavResult.TEMPORARILY_REJECTED
        force = mode == px4.AUTO_LAND
        if self.armed and not force and not self.can_run(mode, now):
            return MavResult.TEMPORARILY_REJECTED
        self._set_user_mode(mode, now)
        return MavResult.ACCEPTED

    def _set_user_mode(self, mode: Px4Mode, now: float) -> None:
        if self.failsafe is not None:
            self._event(f"failsafe cleared by a mode change to {mode.name}")
        self.failsafe = None
        self._delay_pending = False
        if mode != self.user_mode:
            self._event(f"mode {self.user_mode.name} -> {mode.name}")
        self.user_mode = mode
        if mode not in PREVENTS_ARMING and mode != px4.AUTO_TAKEOFF:
            self.nav_after_disarm = mode

    def arm(self, force: bool, now: float) -> MavResult:
        if self.armed:
            return MavResult.ACCEPTED
        if not force:
            if not self.landed:
                return MavResult.TEMPORARILY_REJECTED
            if self.user_mode in PREVENTS_ARMING or not self.can_run(self.user_mode, now):
                return MavResult.TEMPORARILY_REJECTED
        self.armed = True
        self._armed_at_s = now
        self._flew = not self.landed
        self._landed_since_s = now if self.landed else None
        self._event(f"armed in {self.user_mode.name}")
        return MavResult.ACCEPTED

    def disarm(self, force: bool, now: float, reason: str = "command") -> MavResult:
        if not self.armed:
            return MavResult.ACCEPTED
        if not self.landed and not force:
            return MavResult.TEMPORARILY_REJECTED
        self.armed = False
        self.failsafe = None
        self._delay_pending = False
        if self.user_mode != px4.TERMINATION:
            self.user_mode = self.nav_after_disarm
        self._event(f"disarmed ({reason}), mode {self.user_mode.name}")
        return MavResult.ACCEPTED

    def takeoff(self, now: float) -> MavResult:
        return self.set_mode(px4.AUTO_TAKEOFF, now)

    def land(self, now: float) -> MavResult:
        return self.set_mode(px4.AUTO_LAND, now)

    def terminate(self, now: float) -> None:
        self._set_user_mode(px4.TERMINATION, now)
        self.disarm(True, now, "termination")

    # ---------------------------------------------------------------- periodic
    def update(self, now: float, landed: bool, takeoff_done: bool = False) -> None:
        """Advance the rules to ``now`` with the vehicle's landed state (and the navigator's
        takeoff completion)."""
        if landed != self.landed:
            self.landed = landed
            self._landed_since_s = now if landed else None
            if not landed and self.armed:
                self._flew = True
        if not self.armed:
            return
        # offboard loss (only while OFFBOARD is intended)
        if self.failsafe is None and self.user_mode == px4.OFFBOARD and not self.offboard_signal(now):
            action, delayed = OFFBOARD_LOSS_ACTIONS.get(int(self.param("COM_OBL_RC_ACT")), (px4.POSCTL, False))
            delay = float(self.param("COM_FAIL_ACT_T")) if delayed else 0.0
            self.failsafe = Failsafe(action, now, now + delay)
            self._delay_pending = delay > 0.0
            if action is not None:
                self.user_mode = action  # PX4 sets the user intention to the action's mode
            self._event(f"offboard setpoints lost for > {float(self.param('COM_OF_LOSS_T')):g} s: "
                        f"{'hold, then ' if delay > 0 else ''}{action.name if action else 'disarm'}")
        fs = self.failsafe
        if fs is not None and self._delay_pending and now >= fs.act_at_s:
            self._delay_pending = False
            if fs.mode is None:
                self.disarm(True, now, "offboard-loss failsafe")
                return
            if fs.mode == px4.TERMINATION:
                self.terminate(now)
                return
            self._event(f"failsafe action: {fs.mode.name}")
        if takeoff_done and self.mode == px4.AUTO_TAKEOFF:
            self._set_user_mode(px4.AUTO_LOITER, now)
        # auto-disarm on the ground
        if landed and self._landed_since_s is not None:
            on_ground = now - self._landed_since_s
            t_land = float(self.param("COM_DISARM_LAND"))
            t_pre = float(self.param("COM_DISARM_PRFLT"))
            if self._flew and t_land > 0 and on_ground >= t_land:
                self.disarm(True, now, "landed")
            elif not self._flew and t_pre > 0 and now - self._armed_at_s >= t_pre and self.mode != px4.AUTO_TAKEOFF:
                self.disarm(True, now, "no takeoff (COM_DISARM_PRFLT)")
