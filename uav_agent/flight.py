"""The flight sequence a PX4 user expects, on its own thread (``FlightSequencer.run``).

wait_link -> preflight -> wait_tag -> arming -> takeoff -> prestream -> offboard -> follow ->
landing -> landed (``Phase``). The autopilot's heartbeat first; then its parameters: the hover
thrust (``MPC_THR_HOVER``, for the setpoints' thrust) and the offboard-loss failsafe
(``COM_OF_LOSS_T``, ``COM_OBL_RC_ACT``: unsafe values are refused before arming); a first tag
detection; arm; PX4 takeoff to the reference height; setpoints streamed for ``prestream_s``
(PX4 refuses OFFBOARD without a prior stream) before OFFBOARD is requested; follow until a land
is requested (``copa uav land``, SIGTERM, a failsafe) or the autopilot leaves OFFBOARD by itself
(its own failsafe: the agent then stops streaming and lets it land). With ``arm: false``
(``--no-arm``) the agent never arms or switches modes: it streams once it has a relative state
(``wait_pilot``) and follows while a person has the vehicle armed in OFFBOARD.

Every blocking MAVLink exchange (commands with ACKs and retries, parameter reads) happens here,
never in the control loop; the loop reads ``streaming`` (send setpoints?) and ``follow_t0_s``
(the reference's time origin). Every wait is bounded and ends when ``stop`` is set.
"""

from __future__ import annotations

import enum
import logging
import threading
import time
from typing import Callable

from uav_agent.config import FailsafeConfig, FlightConfig
from uav_agent.mavlink import px4
from uav_agent.mavlink.errors import LinkError

log = logging.getLogger(__name__)

_POLL_S = 0.05


class Phase(str, enum.Enum):
    WAIT_LINK = "wait_link"
    PREFLIGHT = "preflight"
    WAIT_TAG = "wait_tag"
    ARMING = "arming"
    TAKEOFF = "takeoff"
    PRESTREAM = "prestream"
    OFFBOARD = "offboard"
    FOLLOW = "follow"
    WAIT_PILOT = "wait_pilot"
    LANDING = "landing"
    LANDED = "landed"
    ABORTED = "aborted"


STREAMING_PHASES = frozenset({Phase.PRESTREAM, Phase.OFFBOARD, Phase.FOLLOW, Phase.WAIT_PILOT})


class FlightAborted(Exception):
    """The sequence cannot go on (the reason is the message)."""


class FlightSequencer:
    """See the module docstring. ``link``: a ``uav_agent.mavlink.link.MavlinkLink``; has_state():
    whether the pipeline has a relative state (a tag was seen); height_m(): the UAV's height above
    its take-off point (m) from the autopilot's local position, None if unknown; takeoff_height_m:
    the reference's height (m) unless the config sets one."""

    def __init__(self, cfg: FlightConfig, failsafe: FailsafeConfig, link, has_state: Callable[[], bool],
                 height_m: Callable[[], float | None], takeoff_height_m: float, stop: threading.Event,
                 clock: Callable[[], float] = time.time, on_phase: Callable[[Phase, str], None] | None = None):
        self.cfg = cfg
        self.failsafe = failsafe
        self.link = link
        self.has_state = has_state
        self.height_m = height_m
        self.takeoff_height_m = cfg.takeoff_height_m or takeoff_height_m
        self.stop = stop
        self.clock = clock
        self.on_phase = on_phase
        self._lock = threading.Lock()
        self._phase = Phase.WAIT_LINK
        self._land = threading.Event()
        self.land_reason = ""
        self.follow_t0_s: float | None = None
        self.error: str | None = None
        self.params = None
        self.flew = False  # armed (by us or the pilot) at some point

    # ------------------------------------------------------------------ state

    @property
    def phase(self) -> Phase:
        with self._lock:
            return self._phase

    @property
    def streaming(self) -> bool:
        return self.phase in STREAMING_PHASES

    def _set(self, phase: Phase, note: str = "") -> None:
        with self._lock:
            if phase is self._phase:
                return
            self._phase = phase
        log.info("flight: %s%s", phase.value, f" ({note})" if note else "")
        if self.on_phase is not None:
            self.on_phase(phase, note)

    def request_land(self, reason: str) -> None:
        """Land now (``copa uav land``, a failsafe, SIGTERM): the sequencer sends the land command."""
        if not self._land.is_set():
            self.land_reason = reason
            self._land.set()

    # ------------------------------------------------------------------ waits

    def _wait(self, cond: Callable[[], bool], timeout_s: float, land_ends: bool = True) -> bool:
        """True once cond() holds; False at the timeout, on stop, or on a land request."""
        deadline = self.clock() + timeout_s
        while not cond():
            if self.stop.is_set() or (land_ends and self._land.is_set()) or self.clock() >= deadline:
                return False
            self.stop.wait(_POLL_S)
        return True

    def _hb(self):
        return self.link.heartbeat()

    def _armed(self) -> bool:
        hb = self._hb()
        return bool(hb is not None and hb.armed)

    def _offboard(self) -> bool:
        hb = self._hb()
        return bool(hb is not None and hb.mode.is_offboard)

    # ------------------------------------------------------------------ the sequence

    def run(self) -> None:
        """The whole sequence; returns when landed, aborted, or stopped."""
        try:
            self._sequence()
        except FlightAborted as err:
            self.error = str(err)
            log.error("flight aborted: %s", err)
            if self.flew and self._armed():
                self._land_now(f"aborted: {err}")
            self._set(Phase.ABORTED, str(err))
        except LinkError as err:
            self.error = str(err)
            log.error("flight: %s", err)
            self._set(Phase.ABORTED, str(err))

    def _sequence(self) -> None:
        cfg = self.cfg
        self._set(Phase.WAIT_LINK)
        if not self._wait(lambda: self.link.health().alive, cfg.heartbeat_timeout_s, land_ends=False):
            if self.stop.is_set():
                return
            raise FlightAborted(f"no heartbeat from the autopilot within {cfg.heartbeat_timeout_s:g} s")
        self._set(Phase.PREFLIGHT)
        self.params = params = self.link.read_vehicle_params()
        fs = self.failsafe
        problems = px4.offboard_failsafe_problems(params.offboard_loss_timeout_s, params.offboard_loss_action,
                                                  max_timeout_s=fs.max_offboard_loss_timeout_s)
        if params.offboard_loss_timeout_s < fs.min_offboard_loss_timeout_s:
            problems.append(f"COM_OF_LOSS_T = {params.offboard_loss_timeout_s:g} s is below "
                            f"{fs.min_offboard_loss_timeout_s:g} s")
        if not 0.0 < params.hover_thrust <= cfg.max_hover_thrust:
            problems.append(f"MPC_THR_HOVER = {params.hover_thrust:g} (must be in (0, {cfg.max_hover_thrust:g}])")
        if problems:
            raise FlightAborted("unsafe autopilot parameters: " + "; ".join(problems))
        self.link.set_hover_thrust(params.hover_thrust)
        if not cfg.arm:
            self._pilot_flies()
            return
        if cfg.require_tag_before_arm:
            self._wait_tag()
        if self.stop.is_set() or self._land.is_set():
            return
        self._set(Phase.ARMING)
        if not self._armed():
            r = self.link.arm()
            if not r.accepted:
                raise FlightAborted(f"arming refused: {r.name}")
            if not self._wait(self._armed, 3.0):
                raise FlightAborted("the autopilot did not report armed within 3 s")
        self.flew = True
        self._set(Phase.TAKEOFF, f"to {self.takeoff_height_m:.2f} m")
        r = self.link.takeoff(self.takeoff_height_m)
        if not r.accepted:
            raise FlightAborted(f"takeoff refused: {r.name}")

        def at_height() -> bool:
            h = self.height_m()
            return h is not None and h >= self.takeoff_height_m - cfg.takeoff_tolerance_m

        if not self._wait(at_height, cfg.takeoff_timeout_s):
            if self._land.is_set() or self.stop.is_set():
                self._land_now(self.land_reason or "stopped during takeoff")
                return
            raise FlightAborted(f"not at {self.takeoff_height_m:.2f} m within {cfg.takeoff_timeout_s:g} s")
        if not cfg.require_tag_before_arm:
            self._wait_tag()
        if self._land.is_set() or self.stop.is_set():
            self._land_now(self.land_reason or "stopped")
            return
        self._set(Phase.PRESTREAM, f"{cfg.prestream_s:g} s of setpoints")
        self._wait(lambda: False, cfg.prestream_s)
        if self._land.is_set() or self.stop.is_set():
            self._land_now(self.land_reason or "stopped")
            return
        self._set(Phase.OFFBOARD)
        for attempt in range(1, cfg.offboard_attempts + 1):
            r = self.link.set_mode(px4.OFFBOARD)
            if r.accepted:
                break
            log.warning("OFFBOARD refused (%s), attempt %d of %d", r.name, attempt, cfg.offboard_attempts)
            self._wait(lambda: False, 0.5)
        else:
            raise FlightAborted(f"OFFBOARD refused {cfg.offboard_attempts} times")
        self.follow_t0_s = self.clock()
        self._set(Phase.FOLLOW)
        # follow until a land request, a stop, or the autopilot leaving OFFBOARD (its failsafe)
        left = [0]

        def done() -> bool:
            if self._land.is_set() or self.stop.is_set():
                return True
            left[0] = left[0] + 1 if not self._offboard() else 0
            return left[0] * _POLL_S > 1.5  # a heartbeat (1 Hz) without OFFBOARD, then one more
        self._wait(done, float("inf"), land_ends=False)
        if not (self._land.is_set() or self.stop.is_set()):
            hb = self._hb()
            self.land_reason = f"the autopilot left OFFBOARD ({hb.mode.name if hb else '?'})"
            log.warning("flight: %s; its failsafe lands the vehicle", self.land_reason)
            self._set(Phase.LANDING, self.land_reason)
            self._wait(lambda: not self._armed(), self.cfg.land_timeout_s, land_ends=False)
            self._set(Phase.LANDED)
            return
        self._land_now(self.land_reason or "stopped")

    def _wait_tag(self) -> None:
        self._set(Phase.WAIT_TAG)
        if not self._wait(self.has_state, self.cfg.tag_timeout_s):
            if self.stop.is_set() or self._land.is_set():
                return
            raise FlightAborted(f"no tag detection within {self.cfg.tag_timeout_s:g} s")

    def _pilot_flies(self) -> None:
        """``arm: false``: stream once a state exists; follow while the pilot has it in OFFBOARD."""
        self._wait_tag()
        while not (self.stop.is_set() or self._land.is_set()):
            self._set(Phase.WAIT_PILOT, "waiting for a person to arm and switch to OFFBOARD")
            if not self._wait(lambda: self._armed() and self._offboard(), float("inf")):
                break
            self.flew = True
            self.follow_t0_s = self.clock()
            self._set(Phase.FOLLOW, "the pilot switched to OFFBOARD")
            self._wait(lambda: not (self._armed() and self._offboard()), float("inf"))
        if self._land.is_set() and self._armed():
            self._land_now(self.land_reason)

    def _land_now(self, reason: str) -> None:
        """Send the land command (the autopilot lands by itself) and, unless stopping, wait for
        the disarm. On a stop the agent does not wait for the touchdown (a node stops within 2 s;
        AUTO.LAND needs no companion computer)."""
        self._set(Phase.LANDING, reason)
        try:
            r = self.link.land()
            if not r.accepted:
                log.error("land refused: %s", r.name)
        except LinkError as err:
            log.error("land: %s", err)
            return
        if not self.stop.is_set():
            self._wait(lambda: not self._armed(), self.cfg.land_timeout_s, land_ends=False)
            self._set(Phase.LANDED)
