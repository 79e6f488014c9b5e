"""The agent's health state: nominal -> degraded -> failsafe, from its inputs' ages and the MPC.

Pure: ``assess(inputs, cfg) -> Assessment``; ``Supervisor`` keeps the current mode and reports each
change once (for the log, the status message, Rerun and the HEARTBEAT's system status). Every
reason has a short code (``Assessment.codes``, published in the status notes as ``reasons``), so a
monitor can tell which input failed without parsing the text.

- degraded: UGV motion older than ``ugv_stale_s`` (``ugv_stale``: the predictor holds its last
  forecast); the target unseen longer than ``target_lost_s`` (``target_lost``: the agent holds
  its relative position and the MPC keeps the camera on the predicted target); no tag pose
  accepted recently while frames arrive (``tag_missing``: the estimator dead-reckons); no camera
  frame for ``camera_stale_s`` (``camera_silent``); frames that repeat the previous one
  (``camera_frozen``) or arrive too old (``camera_stale``); no attitude from the autopilot for
  ``autopilot_stale_s`` (``autopilot_silent``); attitude arriving ``attitude_delay_s`` later than
  usual (``attitude_delayed``); the gimbal not following its commands (``gimbal_stuck``); the MPC
  answering with its shifted previous plan or hover for ``mpc_fallback_steps`` steps in a row
  (``mpc_fallback``; a lone step that ran out of its time budget is only counted).
- failsafe: the flight-controller link lost (``fc_link_lost``, no heartbeat for the link's
  ``link_timeout_s``); the target unseen longer than ``target_lost_failsafe_s``
  (``target_lost``); the MPC in hover fallback longer than ``mpc_failure_failsafe_s``
  (``mpc_failing``); no relative state for longer than ``no_state_failsafe_s`` while flying
  (``no_state``). The agent then lands (or, with the link lost, stops streaming so the autopilot's
  offboard-loss failsafe acts).

Input monitors (pure, fed by the node): ``SenderClock`` (how late a stream arrives, from the
sender's own clock) and ``GimbalTracker`` (commanded vs measured gimbal motion, and the probe
that moves a gimbal the controller asks to hold still, so that a jam still shows).
"""

from __future__ import annotations

import bisect
import collections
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
    setpoints (or should). The monitors' fields default to "healthy" so a host that has no such
    input (a unit test, the in-process loop) need not give them."""

    ugv_age_s: float
    time_since_seen_s: float
    mpc_status: str
    mpc_failure_s: float
    no_state_s: float
    fc_link_alive: bool
    flying: bool
    camera_age_s: float = 0.0
    camera_verdict: str = "ok"  # the latest frame: 'ok' | 'frozen' | 'repeated' | 'stale'
    dead_reckoning: bool = False
    attitude_age_s: float = 0.0
    attitude_delay_s: float = 0.0
    gimbal_stuck: bool = False
    mpc_fallback_steps: int | None = None  # MPC steps in a row on a fallback (None: judge the status alone)


@dataclass(frozen=True)
class Assessment:
    mode: Mode
    reasons: tuple[str, ...]
    codes: tuple[str, ...] = ()

    @property
    def text(self) -> str:
        return ", ".join(self.reasons) if self.reasons else "all inputs valid"


NEVER_S = 1e9  # an input's age at or above this: it has never arrived (ages start at +inf)


def _silent(what: str, age_s: float) -> str:
    """'no <what> for 0.35 s', or 'no <what> yet' for an input that has never arrived."""
    return f"no {what} yet" if not age_s < NEVER_S else f"no {what} for {age_s:.2f} s"


def assess(x: SupervisorInputs, cfg: FailsafeConfig) -> Assessment:
    """The mode for these inputs (see the module docstring); reasons name each failing input."""
    failsafe: list[tuple[str, str]] = []
    degraded: list[tuple[str, str]] = []
    if not x.fc_link_alive:
        (failsafe if x.flying else degraded).append(("fc_link_lost", "flight-controller link lost"))
    elif x.attitude_age_s > cfg.autopilot_stale_s:
        degraded.append(("autopilot_silent", _silent("attitude", x.attitude_age_s)))
    if x.attitude_delay_s > cfg.attitude_delay_s:
        degraded.append(("attitude_delayed", f"attitude {1e3 * x.attitude_delay_s:.0f} ms late"))
    if x.flying and math.isfinite(x.time_since_seen_s) and x.time_since_seen_s > cfg.target_lost_failsafe_s:
        failsafe.append(("target_lost", f"target unseen {x.time_since_seen_s:.1f} s"))
    elif x.time_since_seen_s > cfg.target_lost_s:
        degraded.append(("target_lost", "target never seen" if not math.isfinite(x.time_since_seen_s)
                         else f"target unseen {x.time_since_seen_s:.1f} s"))
    if x.camera_age_s > cfg.camera_stale_s:
        degraded.append(("camera_silent", _silent("camera frame", x.camera_age_s)))
    elif x.camera_verdict in ("frozen", "repeated"):
        degraded.append(("camera_frozen", f"camera frozen ({x.camera_verdict} frames)"))
    elif x.camera_verdict == "stale":
        degraded.append(("camera_stale", "camera frames arrive too old"))
    elif x.dead_reckoning:
        degraded.append(("tag_missing", "no tag pose accepted: dead reckoning"))
    if x.gimbal_stuck:
        degraded.append(("gimbal_stuck", "gimbal does not follow its commands"))
    if x.mpc_failure_s > cfg.mpc_failure_failsafe_s:
        failsafe.append(("mpc_failing", f"MPC failing {x.mpc_failure_s:.1f} s"))
    elif x.mpc_status not in ("ok", "", "no_state") and (
            x.mpc_fallback_steps is None or x.mpc_fallback_steps >= cfg.mpc_fallback_steps):
        degraded.append(("mpc_fallback", f"MPC {x.mpc_status}"))
    if x.flying and x.no_state_s > cfg.no_state_failsafe_s:
        failsafe.append(("no_state", f"no relative state {x.no_state_s:.1f} s"))
    elif x.mpc_status == "no_state":
        degraded.append(("no_state", "no relative state"))
    if x.ugv_age_s > cfg.ugv_stale_s:
        degraded.append(("ugv_stale", _silent("UGV motion", x.ugv_age_s)))
    both = failsafe + degraded
    mode = Mode.FAILSAFE if failsafe else Mode.DEGRADED if degraded else Mode.NOMINAL
    return Assessment(mode, tuple(t for _, t in both), tuple(c for c, _ in both))


class Supervisor:
    """The current mode; ``update`` returns the new Assessment when the mode or its reasons'
    codes changed (else None). A failsafe latches until ``reset``: a UAV that started landing
    keeps landing (its failsafe reasons stay listed, the other reasons keep being updated).
    Before the flight (``flying`` False) nothing latches: a link not heard yet or a target not
    seen yet is a degraded state the flight sequence waits out. With ``now_s`` given, a degraded
    reason is kept for ``cfg.reason_hold_s`` after it last held: an input at the edge of its limit
    does not make the mode flap (a reason is raised at once, cleared only after the hold)."""

    def __init__(self, cfg: FailsafeConfig):
        self.cfg = cfg
        self.current = Assessment(Mode.NOMINAL, ())
        self.changes = 0
        self._latched: Assessment | None = None
        self._recent: dict[str, tuple[float, str]] = {}  # degraded code -> (last time it held, text)

    def update(self, inputs: SupervisorInputs, now_s: float | None = None) -> Assessment | None:
        a = assess(inputs, self.cfg)
        if now_s is not None and a.mode is not Mode.FAILSAFE:
            for c, t in zip(a.codes, a.reasons):
                self._recent[c] = (now_s, t)
            held = [(c, t) for c, (t_last, t) in self._recent.items()
                    if c not in a.codes and now_s - t_last <= self.cfg.reason_hold_s]
            self._recent = {c: v for c, v in self._recent.items() if now_s - v[0] <= self.cfg.reason_hold_s}
            if held:
                a = Assessment(Mode.DEGRADED, a.reasons + tuple(t for _, t in held), a.codes + tuple(c for c, _ in held))
        if self._latched is not None and a.mode is not Mode.FAILSAFE:
            la = self._latched
            extra = [(c, t) for c, t in zip(a.codes, a.reasons) if c not in la.codes]
            a = Assessment(Mode.FAILSAFE, la.reasons + tuple(t for _, t in extra), la.codes + tuple(c for c, _ in extra))
        if self._latched is None and a.mode is Mode.FAILSAFE and inputs.flying:
            self._latched = a
        changed = a.mode is not self.current.mode or a.codes != self.current.codes
        self.current = a
        if changed:
            self.changes += 1
            return a
        return None

    def reset(self) -> None:
        self.current, self._latched, self._recent = Assessment(Mode.NOMINAL, ()), None, {}


# ------------------------------------------------------------------------------------ input monitors


class SenderClock:
    """How late a stream arrives, from the sender's own clock (e.g. PX4's ``time_boot_ms``).

    ``update(recv_s, sender_s)`` returns the delay (s) of this message: its offset
    ``recv_s - sender_s`` above the smallest offset seen in the last ``window_s`` (the quickest
    delivery: transport latency plus the clocks' offset, both unknown and irrelevant). A sender
    whose clock went back (a reboot) starts the window over (``resets``). A delay that lasts longer
    than the window becomes the new normal: the window bounds how long a permanent change in
    latency is reported (and how slowly the clocks may drift apart)."""

    def __init__(self, window_s: float, reboot_jump_s: float = 0.5):
        self.window_s = float(window_s)
        self.reboot_jump_s = float(reboot_jump_s)
        self._min: collections.deque[tuple[float, float]] = collections.deque()  # (recv_s, offset), rising
        self._last_sender: float | None = None
        self.resets = 0
        self.delay_s = 0.0

    def update(self, recv_s: float, sender_s: float) -> float:
        if self._last_sender is not None and sender_s < self._last_sender - self.reboot_jump_s:
            self._min.clear()
            self.resets += 1
        self._last_sender = sender_s
        off = recv_s - sender_s
        q = self._min
        while q and q[-1][1] >= off:
            q.pop()
        q.append((recv_s, off))
        while q and q[0][0] < recv_s - self.window_s:
            q.popleft()
        self.delay_s = max(0.0, off - q[0][1])
        return self.delay_s

    def stamp(self, recv_s: float, sender_s: float) -> float:
        """The time (receiver's clock, s) the message describes: its arrival minus its lateness
        (``update``), i.e. the sender's stamp on our clock plus the quickest recent latency."""
        return recv_s - self.update(recv_s, sender_s)


class GimbalTracker:
    """Does the gimbal follow its rate commands? ``command(t, rate)`` records each command sent
    (rad/s), ``feedback(t, angle)`` each measured angle (rad). ``stuck(t)``: over the last
    ``window_s`` (shifted by ``lag_s``: servo lag plus feedback latency) the commanded motion
    exceeds ``min_motion_rad``, the measured motion in that direction is below ``ratio`` of it and
    the measured angle hardly moved at all (its range in the window below half ``min_motion_rad``:
    a gimbal that lags or overshoots still moves; a jammed one does not).
    While the commands ask for little motion nothing is judged: the last verdict holds for
    ``hold_s``, or ends as soon as the gimbal is seen to move by ``min_motion_rad``.

    A gimbal asked to hold still cannot be told from a jammed one, so the tracker can ask it to
    move: ``probe(t)`` is a rate (rad/s) to add to the command, a square wave of
    ±``probe_rate_rad_s`` with ``probe_half_period_s`` halves (so the angle ripples in a triangle
    of probe_rate * half_period peak to peak), while the controller's own commands (``command``'s
    rate less its ``probe``) have asked for less than ``min_motion_rad`` per window for longer
    than ``probe_after_s``. Each half is long enough for the window to judge it."""

    def __init__(self, window_s: float, lag_s: float, min_motion_rad: float, ratio: float, hold_s: float = 1.0,
                 span_s: float = 0.0, probe_rate_rad_s: float = 0.0, probe_half_period_s: float = 0.1,
                 probe_after_s: float = 0.05):
        self.window_s, self.lag_s = float(window_s), float(lag_s)
        self.min_motion_rad, self.ratio = float(min_motion_rad), float(ratio)
        self.span_s = max(float(span_s), window_s + lag_s + 0.1)
        self.hold_s = float(hold_s)
        self.probe_rate_rad_s, self.probe_half_period_s = float(probe_rate_rad_s), float(probe_half_period_s)
        self.probe_after_s = float(probe_after_s)
        self._judged_s = -math.inf
        self._own_moved_s = -math.inf  # last time the controller's own commands sufficed to judge
        self._probe_t0: float | None = None  # start of the running probe
        self.probes = 0  # probes started
        self._cmd: collections.deque[tuple[float, float, float]] = collections.deque()  # (t, rate, own rate)
        self._t: list[float] = []
        self._a: list[float] = []
        self.verdict = False

    def command(self, t_s: float, rate_rad_s: float, probe_rad_s: float = 0.0) -> None:
        """A rate command sent at t_s (rad/s), of which probe_rad_s was ``probe``'s."""
        if math.isfinite(rate_rad_s) and math.isfinite(probe_rad_s) and (not self._cmd or t_s > self._cmd[-1][0]):
            self._cmd.append((t_s, float(rate_rad_s), float(rate_rad_s) - float(probe_rad_s)))
            while self._cmd and self._cmd[0][0] < t_s - self.span_s:
                self._cmd.popleft()
            if self._cmd[0][0] <= t_s - self.window_s and \
                    abs(self._commanded(t_s - self.window_s, t_s, own=True)) >= self.min_motion_rad:
                self._own_moved_s = t_s

    def probe(self, t_s: float) -> float:
        """The probing rate (rad/s) to add to the command sent at t_s: 0 unless the controller has
        asked for too little motion to judge for longer than ``probe_after_s``."""
        if self.probe_rate_rad_s <= 0.0 or not self._cmd or t_s - self._own_moved_s <= self.probe_after_s:
            self._probe_t0 = None
            return 0.0
        if self._probe_t0 is None:
            self._probe_t0 = t_s
            self.probes += 1
        half = int((t_s - self._probe_t0) / self.probe_half_period_s)
        return self.probe_rate_rad_s if half % 2 == 0 else -self.probe_rate_rad_s

    def feedback(self, t_s: float, angle_rad: float) -> None:
        if math.isfinite(angle_rad) and (not self._t or t_s > self._t[-1]):
            self._t.append(t_s)
            self._a.append(float(angle_rad))
            if self._t[0] < t_s - self.span_s:
                k = bisect.bisect_left(self._t, t_s - self.span_s)
                del self._t[:k], self._a[:k]

    def _commanded(self, t0: float, t1: float, own: bool = False) -> float:
        """Integral of the held rate commands (own: less the probe) over [t0, t1] (rad)."""
        total, cmds, j = 0.0, list(self._cmd), 2 if own else 1
        for i, c in enumerate(cmds):
            t, r = c[0], c[j]
            t_next = cmds[i + 1][0] if i + 1 < len(cmds) else t1
            a, b = max(t, t0), min(t_next, t1)
            if b > a:
                total += r * (b - a)
        return total

    def _angle_at(self, t: float) -> float | None:
        if not self._t or t < self._t[0]:
            return None
        i = bisect.bisect_right(self._t, t) - 1
        return self._a[i]

    def stuck(self, t_s: float) -> bool:
        if not self._t:
            return self.verdict
        t1 = self._t[-1]  # judge up to the newest feedback
        t0 = t1 - self.window_s
        a0 = self._angle_at(t0)
        if a0 is None or not self._cmd or self._cmd[0][0] > t0 - self.lag_s:
            return self.verdict
        c = self._commanded(t0 - self.lag_s, t1 - self.lag_s)
        if abs(c) < self.min_motion_rad:
            if self.verdict and (abs(self._a[-1] - a0) >= self.min_motion_rad or t1 - self._judged_s > self.hold_s):
                self.verdict = False
            return self.verdict
        m = (self._a[-1] - a0) * math.copysign(1.0, c)  # measured motion in the commanded direction
        k = bisect.bisect_left(self._t, t0)
        seen = self._a[max(0, k - 1):]
        self.verdict = m < self.ratio * abs(c) and max(seen) - min(seen) < 0.5 * self.min_motion_rad
        self._judged_s = t1
        return self.verdict
