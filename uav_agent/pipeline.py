"""The UAV pipeline: perception -> estimator -> predictor -> controller, one object for every host.

``copa uav`` on the robot and the simulator's closed loop (``sim.closed_loop``) host this same
object, so the experiments measure the code that flies. Its inputs are pushed as they arrive
(``on_*``), each stamped with its capture time on the host's clock (simulated time in process,
``time.time()`` on the robot); ``step(t_s)`` is called at the controller rate and returns the
command, never waiting on perception: it uses the newest estimate.

Perception (``Perception``):

- ``truth``: the simulator's measurement model (``sim.sensors``: the relative state with noise and
  latency) arrives as a ``RelativeStateMeasurement``; it is passed to the controller as is (the
  paper's comparison setting, no camera in the loop).
- ``tags``: camera frames go through the AprilTag-bundle detector (``on_frame``), the bundle pose,
  the gimbal feedback and the autopilot's attitude feed the relative-state estimator, whose
  estimate is the controller's state.

Either way the UGV-motion messages (``on_ugv_motion``) form the history the target-motion
predictor reads (the controller owns its predictor), and every command leaves through
``uav_agent.setpoint.sanitize``. The pipeline is thread-safe: a node may push frames from a
camera thread while its control loop calls ``step``.
"""

from __future__ import annotations

import bisect
import enum
import threading
from collections import deque
from dataclasses import dataclass, field, replace
from typing import Protocol

import numpy as np

from common.interfaces import Command, Controller, Observation, UGVMotion
from common.model import IX_THETA, NX, target_motion_from_primitives
from uav_agent.perception.types import CameraFrame, Detection
from uav_agent.setpoint import SetpointLimits, hover_command, sanitize


class Perception(str, enum.Enum):
    """Where the controller's relative state comes from (see the module docstring)."""

    TRUTH = "truth"
    TAGS = "tags"


@dataclass(frozen=True)
class RelativeStateMeasurement:
    """``truth`` perception: x (13,) in ``common.model``'s layout as measured at ``stamp_s``;
    while the target is not visible (u_I, v_I) hold the last seen values."""

    stamp_s: float
    x: np.ndarray
    target_visible: bool


class BundleDetector(Protocol):
    def detect(self, frame: CameraFrame) -> Detection: ...


class StateEstimator(Protocol):
    """The relative-state estimator's interface (``uav_agent.estimation``)."""

    def predict(self, t_s: float, u: np.ndarray, psi: np.ndarray) -> None: ...

    def update_tag(self, pose, gimbal_angle_rad: float | None) -> None: ...

    def update_gimbal(self, stamp_s: float, angle_rad: float) -> None: ...

    def update_attitude(self, stamp_s: float, q_W_B: np.ndarray, omega_B: np.ndarray) -> None: ...

    def estimate(self): ...

    def reset(self) -> None: ...


@dataclass
class PipelineCounters:
    """Cumulative counts since start (``as_dict`` for status messages)."""

    steps: int = 0
    frames: int = 0
    detections: int = 0
    frames_without_pose: int = 0
    ugv_messages: int = 0
    ugv_repeated: int = 0
    ugv_rejected: int = 0
    nonfinite_setpoints: int = 0
    envelope_violations: int = 0
    no_state: int = 0
    reasons: dict = field(default_factory=dict)

    def as_dict(self) -> dict[str, int]:
        d = {k: int(v) for k, v in self.__dict__.items() if k != "reasons"}
        d.update({f"no_pose_{k}": int(v) for k, v in self.reasons.items()})
        return d


class _AngleHistory:
    """Stamped gimbal angles (rad) for interpolation at a frame's capture time."""

    def __init__(self, span_s: float):
        self.span_s = span_s
        self.t: deque[float] = deque()
        self.a: deque[float] = deque()

    def add(self, stamp_s: float, angle: float) -> None:
        if self.t and stamp_s <= self.t[-1]:
            return
        self.t.append(stamp_s)
        self.a.append(angle)
        while len(self.t) > 2 and self.t[0] < stamp_s - self.span_s:
            self.t.popleft()
            self.a.popleft()

    def at(self, stamp_s: float) -> float | None:
        if not self.t:
            return None
        ts = list(self.t)
        i = bisect.bisect_left(ts, stamp_s)
        if i <= 0:
            return self.a[0]
        if i >= len(ts):
            return self.a[-1]
        t0, t1 = ts[i - 1], ts[i]
        w = (stamp_s - t0) / (t1 - t0)
        return (1.0 - w) * self.a[i - 1] + w * self.a[i]


class FrameGate:
    """Camera frames before the detector (a node's perception thread): ``check(frame, now_s)`` is
    'ok', or why the frame must not reach the estimator: 'repeated' (stamped no later than the
    last frame let through: the same frame sent again), 'stale' (older than ``max_age_s`` on
    arrival: useless to the estimator, not worth detecting), 'frozen' (the very pixels of the
    previous frame under a new stamp: a frozen sensor or driver; a live sensor's noise never
    repeats). Each verdict is counted (``counts``). Cost: one CRC32 of the image (~0.1 ms at 640x480)."""

    def __init__(self, max_age_s: float):
        self.max_age_s = float(max_age_s)
        self._last_stamp = -float("inf")
        self._last_digest: int | None = None
        self.counts = {"ok": 0, "repeated": 0, "stale": 0, "frozen": 0}
        self.last_verdict = "ok"

    def check(self, frame: CameraFrame, now_s: float) -> str:
        import zlib

        digest = zlib.crc32(np.ascontiguousarray(frame.image).data)
        previous, self._last_digest = self._last_digest, digest
        if frame.stamp_s <= self._last_stamp:
            verdict = "repeated"
        elif now_s - frame.stamp_s > self.max_age_s:
            verdict = "stale"
        elif previous is not None and digest == previous:
            verdict = "frozen"
        else:
            verdict = "ok"
            self._last_stamp = frame.stamp_s
        self.counts[verdict] += 1
        self.last_verdict = verdict
        return verdict


def make_pipeline(controller: Controller, vehicle, perception: Perception | str, period_s: float,
                  ugv_history_s: float = 1.0, perception_setup=None, estimator_cfg=None) -> UAVPipeline:
    """The pipeline with its parts for ``perception``: for ``tags`` the bundle detector
    (``perception_setup``: a ``uav_agent.perception.setup.PerceptionSetup``, or a path to its YAML;
    default configs/perception.yaml with its calibration and bundle files) and the relative-state
    estimator (``estimator_cfg``, default configs/estimator.yaml). ``period_s``: the control
    period (s) the setpoint sanitizer uses."""
    perception = Perception(perception)
    limits = SetpointLimits.from_vehicle(vehicle, period_s)
    if perception is Perception.TRUTH:
        return UAVPipeline(controller, perception, limits, ugv_history_s)
    from uav_agent.estimation import RelativeStateEstimator, load_estimator_config
    from uav_agent.perception.detector import BundleDetector
    from uav_agent.perception.setup import load_perception

    parts = perception_setup if hasattr(perception_setup, "calibration") else load_perception(perception_setup)
    detector = BundleDetector(parts.bundle, parts.calibration, parts.config)
    estimator = RelativeStateEstimator(estimator_cfg or load_estimator_config(), vehicle)
    return UAVPipeline(controller, perception, limits, ugv_history_s, detector=detector, estimator=estimator)


class UAVPipeline:
    """perception -> estimator -> predictor -> controller (see the module docstring).

    controller: a ``common.interfaces.Controller`` (``uav_agent.control.make_controller``);
    limits: the setpoint envelope; ugv_history_s: how much UGV-motion history the predictor
    gets (s); detector / estimator: required for ``Perception.TAGS``.
    """

    def __init__(self, controller: Controller, perception: Perception | str, limits: SetpointLimits,
                 ugv_history_s: float = 1.0, detector: BundleDetector | None = None,
                 estimator: StateEstimator | None = None):
        self.controller = controller
        self.perception = Perception(perception)
        if self.perception is Perception.TAGS and (detector is None or estimator is None):
            raise ValueError("tags perception needs a detector and an estimator")
        self.detector = detector
        self.estimator = estimator
        self.limits = limits
        self.ugv_history_s = float(ugv_history_s)
        self.counters = PipelineCounters()
        self._lock = threading.RLock()
        self._gimbal = _AngleHistory(span_s=1.0)
        self.reset()

    def reset(self, t_s: float = 0.0) -> None:
        with self._lock:
            self.controller.reset(t_s)
            if self.estimator is not None:
                self.estimator.reset()
            self._ugv: deque[UGVMotion] = deque()
            self._meas: RelativeStateMeasurement | None = None
            self._last_seen_s: float | None = None
            self._u_last = np.array([9.81, 0.0, 0.0, 0.0, 0.0])
            self.last_observation: Observation | None = None
            self.last_command: Command | None = None  # as sent (sanitized)
            self.last_raw_command: Command | None = None  # as the controller returned it
            self.last_detection: Detection | None = None
            self.last_estimate = None  # tags perception: the estimator's latest RelativeEstimate

    # ------------------------------------------------------------------ inputs

    def on_ugv_motion(self, msg: UGVMotion) -> bool:
        """One UGV-motion message (stamped by the UGV); out-of-order or non-finite ones are
        rejected and counted, a repeat of the latest (same stamp) is skipped and counted. Returns
        whether it was accepted."""
        vals = (msg.stamp_s, msg.v_x, msg.a_x, msg.omega_z)
        with self._lock:
            if self._ugv and msg.stamp_s == self._ugv[-1].stamp_s and all(np.isfinite(vals)):
                self.counters.ugv_repeated += 1  # the sender re-published its latest estimate
                return False
            if not all(np.isfinite(vals)) or (self._ugv and msg.stamp_s < self._ugv[-1].stamp_s):
                self.counters.ugv_rejected += 1
                return False
            self._ugv.append(msg)
            self.counters.ugv_messages += 1
            return True

    def on_relative_state(self, meas: RelativeStateMeasurement) -> None:
        """``truth`` perception: the newest measured relative state."""
        with self._lock:
            self._meas = meas
            if meas.target_visible:
                self._last_seen_s = meas.stamp_s

    def on_gimbal(self, stamp_s: float, angle_rad: float) -> None:
        """Gimbal angle feedback (rad) at ``stamp_s``."""
        with self._lock:
            self._gimbal.add(stamp_s, angle_rad)
            if self.estimator is not None:
                self.estimator.update_gimbal(stamp_s, angle_rad)

    def on_attitude(self, stamp_s: float, q_W_B: np.ndarray, omega_B: np.ndarray) -> None:
        """The autopilot's attitude (wxyz, W z-up, B FLU) and body rates (rad/s, B) at ``stamp_s``."""
        if self.estimator is not None:
            with self._lock:
                self.estimator.update_attitude(stamp_s, q_W_B, omega_B)

    def on_frame(self, frame: CameraFrame) -> Detection:
        """``tags`` perception: detect the bundle (outside the lock: the slow part) and update the
        estimator at the frame's capture time."""
        det = self.detector.detect(frame)
        with self._lock:
            self.counters.frames += 1
            self.last_detection = det
            if det.pose is None:
                self.counters.frames_without_pose += 1
                key = det.reason or "unknown"
                self.counters.reasons[key] = self.counters.reasons.get(key, 0) + 1
            else:
                self.counters.detections += 1
                self.estimator.update_tag(det.pose, self._gimbal.at(det.pose.stamp_s))
        return det

    # ------------------------------------------------------------------ control cycle

    def ugv_history(self, t_s: float) -> tuple[UGVMotion, ...]:
        """Messages within ``ugv_history_s`` before t_s, oldest first (the latest always kept)."""
        horizon = t_s - self.ugv_history_s - 1e-9
        while len(self._ugv) > 1 and self._ugv[0].stamp_s < horizon:
            self._ugv.popleft()
        return tuple(self._ugv)

    def _psi_now(self) -> np.ndarray:
        if not self._ugv:
            return np.zeros(6)
        m = self._ugv[-1]
        return target_motion_from_primitives(m.v_x, m.a_x, m.omega_z)

    def observe(self, t_s: float) -> Observation | None:
        """The controller's Observation at t_s, or None when no relative state exists yet."""
        history = self.ugv_history(t_s)
        if self.perception is Perception.TRUTH:
            m = self._meas
            if m is None:
                return None
            seen = self._last_seen_s
            return Observation(t_s=t_s, x_rel=m.x, target_visible=m.target_visible, ugv_history=history,
                               time_since_seen_s=0.0 if m.target_visible else (
                                   float("inf") if seen is None else max(0.0, t_s - seen)))
        self.estimator.predict(t_s, self._u_last, self._psi_now())
        est = self.estimator.estimate()
        self.last_estimate = est
        if est is None or not est.valid:
            return None
        return Observation(t_s=t_s, x_rel=np.asarray(est.x, dtype=float), target_visible=bool(est.target_visible),
                           ugv_history=history, time_since_seen_s=float(est.time_since_seen_s))

    def step(self, t_s: float, gimbal_rate_offset: float = 0.0) -> Command:
        """One control cycle at t_s: observation -> controller -> sanitizer. Without a relative
        state yet (nothing seen) the command is a still hover. gimbal_rate_offset (rad/s) is
        added to the controller's gimbal rate before the sanitizer (the node's gimbal probe), so
        the estimator predicts with the rate actually sent."""
        with self._lock:
            self.counters.steps += 1
            obs = self.observe(t_s)
            self.last_observation = obs
            if obs is None:
                self.counters.no_state += 1
                cmd = hover_command("no_state")
                theta = None
            else:
                if obs.x_rel.shape != (NX,):
                    raise ValueError(f"relative state must have shape ({NX},), got {obs.x_rel.shape}")
                cmd = self.controller.step(obs)
                if gimbal_rate_offset:
                    cmd = replace(cmd, gimbal_rate=cmd.gimbal_rate + float(gimbal_rate_offset))
                theta = float(obs.x_rel[IX_THETA])
            self.last_raw_command = cmd
            res = sanitize(cmd, self.limits, theta)
            self.counters.nonfinite_setpoints += int(res.nonfinite)
            self.counters.envelope_violations += res.violations
            cmd = res.command
            self._u_last = np.array([cmd.thrust_m_s2, *np.asarray(cmd.omega_B, dtype=float), cmd.gimbal_rate])
            self.last_command = cmd
            return cmd
