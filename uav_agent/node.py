"""The UAV agent node (``copa uav``): the UAV pipeline on a robot, flying a PX4 over MAVLink.

Threads (the control loop never waits on perception or on a MAVLink exchange):

- the control loop (``common.rate.RateLoop`` at ``control.rate_hz``): the autopilot's newest
  attitude/rates and gimbal angle into the pipeline, one ``pipeline.step`` (estimator ->
  predictor -> MPC -> sanitizer), the setpoint (SET_ATTITUDE_TARGET) and gimbal command out
  while the flight sequence streams, the supervisor (nominal / degraded / failsafe: logged,
  published, in Rerun, in the HEARTBEAT's system status), the Zenoh outputs (estimate, plan,
  forecast, status) and telemetry;
- perception: the newest camera frame (a local camera, or bulk frames over Zenoh from the
  simulator) through the detector into the estimator, at its capture time;
- the flight sequence (``uav_agent.flight.FlightSequencer``): heartbeat, preflight checks, arm,
  takeoff, OFFBOARD, land; every blocking MAVLink exchange happens there;
- Zenoh's and the MAVLink link's receive threads (UGV motion, ``copa uav land``);
- garbage collection (``common.realtime.GcPacer``): automatic collection off after start-up, the
  collector run by the control loop right after each cycle's outputs have left (full collections
  rarely while setpoints stream);
- a watchdog: a control cycle that has not come for ``failsafe.loop_stall_s`` is reported at once
  (logged, status published with the reason ``loop_stall``), while the loop itself is blocked.

Input monitors (``uav_agent.supervisor``): camera frames pass a ``FrameGate`` before the detector
(repeated, stale and frozen frames are counted and never reach the estimator); the autopilot's
attitude is checked for silence (receipt age) and lateness (``SenderClock`` on its
``time_boot_ms``; a late attitude is stamped back by the lateness measured, so the estimator fuses
it at its time); the gimbal's feedback is compared with the rates sent (``GimbalTracker``). Each
failing input is a reason code of the supervisor, published in the status notes (``reasons``).

Fault injection (development only, ``uav_agent.fault_injection``): with an injector (``copa uav
--inject-faults``, refused outside a simulation) the control loop calls it at the top of each
cycle and its clock starts when the flight enters FOLLOW.

Frames: W z-up / B FLU everywhere (PX4's NED/FRD stays inside ``uav_agent.mavlink``). Clock: wall
time ``time.time()`` for every stamp (UGV messages, camera capture, MAVLink receipt).
"""

from __future__ import annotations

import collections
import logging
import math
import threading
import time
from dataclasses import dataclass

import numpy as np

from common.interfaces import UGVMotion
from common.messages import MPCPlan, UAVStateEstimate, UGVMotionForecast, bulk_data
from common.model import IX_P, IX_THETA
from common.node import ExitStatus, NodeError, StatusReporter, TransportError
from common.rate import RateLoop
from common.realtime import GcPacer, paced_gc
from common.reference import Reference
from common.telemetry import Telemetry
from common.topics import topic
from common.transport import Transport, open_transport
from uav_agent.config import UAVAgentConfig, ZenohCameraConfig
from uav_agent.estimation.types import EstimatorStatus
from uav_agent.flight import FlightSequencer, Phase
from uav_agent.mavlink.errors import LinkError
from uav_agent.pipeline import FrameGate, UAVPipeline
from uav_agent.supervisor import GimbalTracker, Mode, SenderClock, Supervisor, SupervisorInputs

log = logging.getLogger(__name__)

ROLE = "uav"
LOOP_WINDOW = 1000  # control cycles kept for the loop-time percentiles in the status notes
MAV_STATE_OF_MODE = {Mode.NOMINAL: "ACTIVE", Mode.DEGRADED: "CRITICAL", Mode.FAILSAFE: "EMERGENCY"}
WATCHDOG_PERIOD_S = 0.01
SETPOINT_GAP_REPORT_S = 0.1  # setpoint gaps longer than this are counted (the fault matrix's target)


class ReferenceClock:
    """The controller's reference, on the flight's time line: before ``start(t0)`` it holds the
    reference's start point (p(0), at rest); after it, ``reference(t - t0)``; ``hold(p)`` holds a
    relative position (target lost) and ``resume()`` continues where the reference was."""

    def __init__(self, reference: Reference):
        self.reference = reference
        self.t0: float | None = None
        self._hold: np.ndarray | None = None
        self._held_at: float | None = None

    def start(self, t0_s: float) -> None:
        self.t0 = float(t0_s)

    def hold(self, p_B_in_N: np.ndarray, t_s: float) -> None:
        if self._hold is None:
            self._hold, self._held_at = np.asarray(p_B_in_N, dtype=float).copy(), t_s

    def resume(self, t_s: float) -> None:
        if self._hold is not None and self.t0 is not None and self._held_at is not None:
            self.t0 += t_s - self._held_at  # the reference continues from where it was held
        self._hold = self._held_at = None

    @property
    def holding(self) -> bool:
        return self._hold is not None

    def sample(self, t_s):
        t = np.atleast_1d(np.asarray(t_s, dtype=float))
        if self._hold is not None:
            return np.tile(self._hold, (t.size, 1)), np.zeros((t.size, 3))
        if self.t0 is None:
            p, _ = self.reference.sample(np.zeros(1))
            return np.tile(p[0], (t.size, 1)), np.zeros((t.size, 3))
        return self.reference.sample(np.maximum(t - self.t0, 0.0))


@dataclass
class _Rates:
    """Next due time per periodic output (s)."""

    estimate: float = 0.0
    plan: float = 0.0
    forecast: float = 0.0


class UAVAgent:
    """One UAV's agent; see the module docstring. ``transport``, ``link`` (``MavlinkLink``) and
    ``camera`` (a ``CameraSource``) are passed in so tests and the simulator can run this code."""

    def __init__(self, cfg: UAVAgentConfig, vehicle, transport: Transport, link, camera, pipeline: UAVPipeline,
                 reference: ReferenceClock, telemetry=None, clock=time.time, injector=None):
        self.cfg = cfg
        self.vehicle = vehicle
        self.transport = transport
        self.link = link
        self.camera = camera
        self.pipeline = pipeline
        self.reference = reference
        self.tele = telemetry
        self.clock = clock
        self.stop = threading.Event()
        self.supervisor = Supervisor(cfg.failsafe)
        self.mode = Mode.NOMINAL
        # before the subscriptions: their callbacks count from the first message on
        self.counts = {"setpoints": 0, "setpoints_refused": 0, "ugv_invalid": 0, "commands": 0, "frames_in": 0,
                       "mode_changes": 0, "overruns": 0, "link_errors": 0, "loop_stalls": 0, "attitude_late": 0,
                       "publish_errors": 0, "setpoint_gaps_over_100ms": 0}
        self._frame_rx: float | None = None  # receipt of the newest camera frame (node clock)
        self._ugv_last_rx: float | None = None
        rid = cfg.robot_id
        self.pub_estimate = transport.publisher(topic("uav_estimate"), rid)
        self.pub_plan = transport.publisher(topic("uav_plan"), rid)
        self.pub_forecast = transport.publisher(topic("uav_forecast"), rid)
        self.status = StatusReporter(f"{ROLE}/{rid}", transport.publisher(topic("uav_status"), rid),
                                     cfg.publish.status_period_s, self._status_counters, notes=self.notes,
                                     loop_rate_hz=self._loop_rate, clock=clock, logger=log)
        self.ugv_sub = transport.subscribe(topic("ugv_motion"), cfg.ugv_id, on_message=self._on_ugv)
        self.cmd_sub = transport.subscribe(topic("uav_command"), rid, on_message=self._on_command)
        self.frame_sub = None
        if isinstance(cfg.camera, ZenohCameraConfig):
            self.frame_sub = transport.subscribe(topic("uav_camera"), cfg.camera.robot or rid,
                                                 on_message=self._on_frame_message)
        self.sequencer = FlightSequencer(cfg.flight, cfg.failsafe, link, self._has_state, self._height,
                                         float(reference.reference.sample(np.zeros(1))[0][0, 2]), self.stop,
                                         clock=clock, on_phase=self._on_phase)
        self.loop: RateLoop | None = None
        self.gc: GcPacer | None = None
        self._rates = _Rates()
        self._last_att_stamp = -math.inf
        self._last_gim_stamp = -math.inf
        self._mpc_fail_since: float | None = None
        self._no_state_since: float | None = None
        self._search_dir = 1.0
        self.loop_ms: collections.deque[float] = collections.deque(maxlen=LOOP_WINDOW)
        self.last_loop_ms = 0.0
        fs = cfg.failsafe
        self.frame_gate = FrameGate(fs.frame_max_age_s)
        self.attitude_clock = SenderClock(fs.attitude_clock_window_s)
        self.gimbal_clock = SenderClock(fs.attitude_clock_window_s)
        self.gimbal_tracker = GimbalTracker(
            fs.gimbal_window_s, fs.gimbal_lag_s, fs.gimbal_min_motion_rad, fs.gimbal_follow_ratio,
            probe_rate_rad_s=fs.gimbal_probe_rate_rad_s, probe_half_period_s=fs.gimbal_probe_half_period_s,
            probe_after_s=fs.gimbal_probe_after_s)
        self._att_rx: float | None = None  # receipt of the newest attitude
        self._att_delay_s = 0.0
        self._gimbal_stuck = False
        self._mpc_fallback_run = 0  # control cycles in a row whose command was an MPC fallback
        self.injector = injector
        self._cycle_started: float | None = None  # time.monotonic() at the start of the running cycle
        self._stalled_since: float | None = None
        self._status_lock = threading.Lock()
        self._last_publish_error_log = -math.inf
        self._last_sp_mono: float | None = None  # when the last setpoint left (monotonic s)
        self._sp_gap_recent_s = 0.0  # the longest gap between setpoints sent since the last status

    # ------------------------------------------------------------------ inputs (other threads)

    def _on_ugv(self, msg) -> None:
        if not (msg.valid and msg.v_x_valid and msg.a_x_valid and msg.omega_z_valid):
            self.counts["ugv_invalid"] += 1
            return
        if self.pipeline.on_ugv_motion(UGVMotion(msg.stamp_s, msg.v_x, msg.a_x, msg.omega_z)):
            self._ugv_last_rx = self.clock()

    def _on_command(self, msg) -> None:
        self.counts["commands"] += 1
        if msg.command == "land":
            log.warning("land requested over Zenoh%s", f": {msg.reason}" if msg.reason else "")
            self.sequencer.request_land(f"copa uav land{': ' + msg.reason if msg.reason else ''}")

    def _on_frame_message(self, header) -> None:
        from uav_agent.perception.frames import frame_from_message

        try:
            frame = frame_from_message(header, bulk_data(header))
        except ValueError:
            return  # counted by the camera source below (corrupt) or the subscription (decode)
        self.counts["frames_in"] += 1
        self._frame_rx = self.clock()
        self.camera.push(frame)

    def _has_state(self) -> bool:
        est = self.pipeline.last_estimate
        return est is not None and est.valid

    def _height(self) -> float | None:
        lp = self.link.local_position()
        return None if lp is None else float(lp.p_B_in_W[2])

    def _on_phase(self, phase: Phase, note: str) -> None:
        now = self.clock()
        if phase is Phase.FOLLOW:
            self.reference.start(self.sequencer.follow_t0_s or now)
            self.reference.resume(now)
            if self.injector is not None:
                self.injector.start(now)
        if self.tele is not None:
            self.tele.text(now, f"flight: {phase.value}{' (' + note + ')' if note else ''}", "INFO")

    # ------------------------------------------------------------------ perception thread

    def perception_loop(self) -> None:
        """Newest frame -> detector -> estimator, until stopped."""
        idle_s = 0.002
        while not self.stop.is_set():
            frame, newer = None, self.camera.read()
            while newer is not None:  # only the newest frame counts; older ones are skipped
                frame, newer = newer, self.camera.read()
            if frame is None:
                self.stop.wait(idle_s)
                continue
            now = self.clock()
            if self.frame_sub is None:  # a local camera: read = received (Zenoh frames: on arrival)
                self._frame_rx = now
            if self.frame_gate.check(frame, now) != "ok":
                continue  # counted; a frozen, repeated or stale frame never reaches the estimator
            det = self.pipeline.on_frame(frame)
            if self.tele is not None:
                uv = det.pose.uv_px if det.pose is not None else None
                self.tele.camera(frame.stamp_s, frame.image, det.corners_px, uv)

    # ------------------------------------------------------------------ control loop

    def step(self) -> None:
        """One control cycle (see the module docstring); its duration is kept (``loop_ms``)."""
        t0 = time.perf_counter()
        self._cycle_started = time.monotonic()
        if self.injector is not None:
            self.injector.before_step(self.clock(), self.clock)  # may block: uav-loop-stall
        if self._stalled_since is not None:
            self._stall_ended()
        self._step()
        self.last_loop_ms = 1e3 * (time.perf_counter() - t0)
        self.loop_ms.append(self.last_loop_ms)

    def _on_attitude(self, att) -> None:
        """A new attitude into the pipeline, stamped at the time it describes: its arrival minus its
        lateness (``SenderClock`` on PX4's ``time_boot_ms``: the quickest recent delivery maps the
        autopilot's clock onto ours). An arrival stamp would add the link's and this process's
        latency to the attitude history that a tag pose, fused at its frame's capture time, is
        compared with."""
        self._att_rx = att.stamp_s
        stamp = self.attitude_clock.stamp(att.stamp_s, 1e-3 * att.time_boot_ms)
        self._att_delay_s = self.attitude_clock.delay_s
        if self._att_delay_s > self.cfg.failsafe.attitude_delay_s:
            self.counts["attitude_late"] += 1
        self.pipeline.on_attitude(stamp, att.q_W_B, att.omega_B)

    def _on_gimbal(self, gim) -> None:
        """Gimbal feedback into the pipeline, stamped back by its lateness as the attitude is (a
        feedback without the device's clock, e.g. a servo's commanded angle: at arrival)."""
        stamp = gim.stamp_s if gim.time_boot_ms <= 0 else self.gimbal_clock.stamp(gim.stamp_s, 1e-3 * gim.time_boot_ms)
        self.pipeline.on_gimbal(stamp, gim.gimbal_angle)
        self.gimbal_tracker.feedback(stamp, gim.gimbal_angle)

    def _step(self) -> None:
        now = self.clock()
        p = self.pipeline
        att = self.link.attitude()
        if att is not None and att.stamp_s > self._last_att_stamp:
            self._last_att_stamp = att.stamp_s
            self._on_attitude(att)
        gim = self.link.gimbal.feedback() if self.link.gimbal is not None else None
        if gim is not None and gim.stamp_s > self._last_gim_stamp:
            self._last_gim_stamp = gim.stamp_s
            self._on_gimbal(gim)
        streaming = self.sequencer.streaming
        # while flying, a gimbal the controller asks to hold still is probed, so that a jam shows
        # (not while searching without a state: the search rate is sent then, and no probe)
        probing = streaming and self.link.gimbal is not None and self._has_state()
        probe = self.gimbal_tracker.probe(now) if probing else 0.0
        cmd = p.step(now, gimbal_rate_offset=probe)
        obs = p.last_observation
        if not streaming:
            self._last_sp_mono = None  # a stream that starts again has no gap to report
        if obs is None:
            self._no_state_since = self._no_state_since or now
        else:
            self._no_state_since = None
        status = (p.last_raw_command.status if p.last_raw_command is not None else "ok")
        failing = status.startswith("fallback_hover") or status == "no_state"
        self._mpc_fallback_run = self._mpc_fallback_run + 1 if status.startswith("fallback") else 0
        self._mpc_fail_since = (self._mpc_fail_since or now) if (failing and obs is not None) else None
        self._supervise(now, obs, status)
        if self.link.health().alive:  # nothing to command before the autopilot is heard
            try:
                if streaming:
                    ok = self.link.send_rates_thrust(cmd.thrust_m_s2, cmd.omega_B)
                    self.counts["setpoints" if ok else "setpoints_refused"] += 1
                    if ok:
                        self._setpoint_sent()
                if self.link.gimbal is not None:
                    rate = cmd.gimbal_rate if obs is not None else self._search_rate()
                    self.link.gimbal.set_rate(rate)
                    self.gimbal_tracker.command(now, rate, probe if obs is not None else 0.0)
            except LinkError as err:  # a send that failed is counted; the loop carries on
                self.counts["link_errors"] += 1
                log.debug("link: %s", err)
        self._publish(now, obs, cmd)
        with self._status_lock:
            self.status.maybe_publish(now)

    def _setpoint_sent(self) -> None:
        """The gap since the previous setpoint as sent (the agent's side of the stream: what the
        vehicle sees adds the transport and, in simulation, the simulator's own stalls)."""
        t = time.monotonic()
        if self._last_sp_mono is not None:
            gap = t - self._last_sp_mono
            self._sp_gap_recent_s = max(self._sp_gap_recent_s, gap)
            if gap > SETPOINT_GAP_REPORT_S:
                self.counts["setpoint_gaps_over_100ms"] += 1
        self._last_sp_mono = t

    def _status_counters(self) -> dict[str, int]:
        """The status message's counters: ``counters()`` and the longest setpoint gap since the
        previous status (``setpoint_gap_recent_ms``, reset by each status)."""
        c = self.counters()
        c["setpoint_gap_recent_ms"] = int(round(1e3 * self._sp_gap_recent_s))
        self._sp_gap_recent_s = 0.0
        return c

    def _search_rate(self) -> float:
        """No relative state yet: sweep the gimbal slowly between its limits to find the bundle."""
        g = self.vehicle.gimbal
        fb = self.link.gimbal.feedback()
        if fb is not None:
            if fb.gimbal_angle >= g.angle_max - 0.05:
                self._search_dir = -1.0
            elif fb.gimbal_angle <= g.angle_min + 0.05:
                self._search_dir = 1.0
        return 0.25 * g.rate_max * self._search_dir

    def _supervise(self, now: float, obs, status: str) -> None:
        flying = self.sequencer.phase in (Phase.FOLLOW, Phase.OFFBOARD, Phase.PRESTREAM)
        since = (now - self._ugv_last_rx) if self._ugv_last_rx is not None else math.inf
        seen = obs.time_since_seen_s if obs is not None else math.inf
        est = self.pipeline.last_estimate
        if self.sequencer.streaming and self.link.health().alive:
            self._gimbal_stuck = self.gimbal_tracker.stuck(now)
        else:
            self._gimbal_stuck = False
        inputs = SupervisorInputs(
            ugv_age_s=since, time_since_seen_s=seen, mpc_status=status, mpc_fallback_steps=self._mpc_fallback_run,
            mpc_failure_s=(now - self._mpc_fail_since) if self._mpc_fail_since is not None else 0.0,
            no_state_s=(now - self._no_state_since) if self._no_state_since is not None else 0.0,
            fc_link_alive=self.link.health().alive, flying=flying,
            camera_age_s=(now - self._frame_rx) if self._frame_rx is not None else math.inf,
            camera_verdict=self.frame_gate.last_verdict,
            dead_reckoning=est is not None and est.status is EstimatorStatus.DEAD_RECKONING,
            attitude_age_s=(now - self._att_rx) if self._att_rx is not None else math.inf,
            attitude_delay_s=self._att_delay_s, gimbal_stuck=self._gimbal_stuck)
        change = self.supervisor.update(inputs, now)
        a = self.supervisor.current
        if self.sequencer.phase is Phase.FOLLOW and obs is not None:
            if seen > self.cfg.failsafe.target_lost_s:
                self.reference.hold(obs.x_rel[IX_P], now)  # hold the relative position; the MPC keeps
            elif self.reference.holding:                    # the camera on the predicted target
                self.reference.resume(now)
        if change is None:
            return
        self.counts["mode_changes"] += 1
        prev_mode, self.mode = self.mode, a.mode
        (log.warning if a.mode is not Mode.NOMINAL else log.info)("mode %s: %s", a.mode.value, a.text)
        try:
            self.link.set_system_status(MAV_STATE_OF_MODE[a.mode])
        except ValueError:
            pass
        if self.tele is not None:
            if a.mode is not prev_mode or self.counts["mode_changes"] == 1:
                self.tele.mode(now, a.mode.value, a.text)
            else:  # same mode, other reasons: a text event all the same
                self.tele.text(now, f"{a.mode.value}: {a.text}", "INFO" if a.mode is Mode.NOMINAL else "WARN")
        if a.mode is Mode.FAILSAFE and flying and inputs.fc_link_alive:
            self.sequencer.request_land(f"failsafe: {a.text}")
        with self._status_lock:
            self.status.publish(now)

    # ------------------------------------------------------------------ watchdog thread

    def watchdog_loop(self) -> None:
        """Report a control loop that stopped cycling (``loop_stall_s``) while it is blocked."""
        limit = self.cfg.failsafe.loop_stall_s
        while not self.stop.wait(WATCHDOG_PERIOD_S):
            started = self._cycle_started
            if started is None or self._stalled_since is not None:
                continue
            if time.monotonic() - started > limit:
                self._stalled_since = started
                self.counts["loop_stalls"] += 1
                now = self.clock()
                log.warning("control loop stalled: no cycle for %.0f ms", 1e3 * (time.monotonic() - started))
                if self.tele is not None:
                    self.tele.text(now, "control loop stalled", "WARN")
                with self._status_lock:
                    self.status.publish(now)

    def _stall_ended(self) -> None:
        since, self._stalled_since = self._stalled_since, None
        gap = time.monotonic() - since if since is not None else 0.0
        log.warning("control loop resumed after %.0f ms", 1e3 * gap)
        if self.tele is not None:
            self.tele.text(self.clock(), f"control loop resumed after {1e3 * gap:.0f} ms", "INFO")

    def _publish(self, now: float, obs, cmd) -> None:
        """The periodic outputs; a value a message refuses (e.g. a diverged plan) is counted
        (``publish_errors``) and logged at most once per status period, never raised into the loop."""
        try:
            self._publish_outputs(now, obs, cmd)
        except ValueError as err:  # pydantic's ValidationError included
            self.counts["publish_errors"] += 1
            if now - self._last_publish_error_log >= self.cfg.publish.status_period_s:
                self._last_publish_error_log = now
                log.warning("output not published (%d in total): %s", self.counts["publish_errors"],
                            str(err).splitlines()[0][:200])

    def _publish_outputs(self, now: float, obs, cmd) -> None:
        r, pub = self._rates, self.cfg.publish
        ctrl = self.pipeline.controller
        sol = getattr(ctrl, "last_solution", None)
        det = self.pipeline.last_detection
        if now >= r.estimate:
            r.estimate = max(r.estimate + 1.0 / pub.estimate_hz, now)
            p_ref, v_ref = self.reference.sample(now)
            est = self.pipeline.last_estimate
            x = obs.x_rel if obs is not None else np.r_[np.zeros(6), 1.0, np.zeros(6)]
            self.pub_estimate.put(UAVStateEstimate(
                stamp_s=now, valid=obs is not None, x=[float(v) for v in x],
                p_ref=tuple(float(v) for v in p_ref[0]), v_ref=tuple(float(v) for v in v_ref[0]),
                target_visible=bool(obs.target_visible) if obs is not None else False,
                time_since_seen_s=(None if obs is None or not math.isfinite(obs.time_since_seen_s)
                                   else float(obs.time_since_seen_s)),
                mode=self.mode.value, phase=self.sequencer.phase.value,
                estimator=est.status.value if est is not None else "", loop_ms=float(self.last_loop_ms),
                mpc_ms=float(sol.timing_ms.get("total", 0.0)) if sol is not None else 0.0,
                detect_ms=float(det.detect_ms) if det is not None else 0.0))
            if self.tele is not None and obs is not None:
                self.tele.estimate(now, obs.x_rel)
                if est is not None:
                    self.tele.estimator_std(now, est.position_sigma_m, est.attitude_sigma_rad)
                self.tele.link_ages(now, self._ages(now))
        if sol is not None and now >= r.plan:
            r.plan = max(r.plan + 1.0 / pub.plan_hz, now)
            self.pub_plan.put(MPCPlan(stamp_s=now, dt_s=ctrl.cfg.dt_s,
                                      p_B_in_N=[tuple(float(v) for v in row[IX_P]) for row in sol.x],
                                      gimbal_angle=[float(v) for v in sol.x[:, IX_THETA]],
                                      status=str(sol.status), solve_ms=float(sol.timing_ms.get("total", 0.0)),
                                      iterations=int(sol.iterations)))
            if self.tele is not None:
                p_ref, _ = self.reference.sample(now + np.arange(sol.x.shape[0]) * ctrl.cfg.dt_s)
                self.tele.reference(now, p_ref)
                self.tele.plan(now, sol.x)
                self.tele.mpc(now, float(sol.timing_ms.get("total", 0.0)), int(sol.iterations),
                              str(sol.osqp_status), str(sol.status),
                              cmd.info.get("disturbance_N_m_s2") if cmd is not None else None)
        pred = getattr(ctrl, "predictor", None)
        hist = self.pipeline.ugv_history(now)
        if pred is not None and hist and now >= r.forecast:
            r.forecast = max(r.forecast + 1.0 / pub.forecast_hz, now)
            v_x0, a_x, w_z = pred.predict_primitives(hist, now)
            self.pub_forecast.put(UGVMotionForecast(stamp_s=now, model=pred.name, dt_s=pred.dt_s, v_x0=float(v_x0),
                                                    a_x=[float(v) for v in a_x], omega_z=[float(v) for v in w_z]))
            if self.tele is not None:
                last = hist[-1]
                self.tele.target_motion(now, last.v_x, last.a_x, last.omega_z, np.asarray(a_x), np.asarray(w_z),
                                        pred.dt_s)

    def _ages(self, now: float) -> dict[str, float]:
        # the inputs the control loop uses (the heartbeat's 1 Hz sawtooth would hide them; a lost
        # link shows as a growing attitude age)
        out = {"ugv_motion": (now - self._ugv_last_rx) if self._ugv_last_rx is not None else math.inf,
               "attitude": (now - self._att_rx) if self._att_rx is not None else math.inf}
        det = self.pipeline.last_detection
        out["camera"] = (now - det.stamp_s) if det is not None else math.inf
        return {k: float(min(v, 1e6)) for k, v in out.items()}

    # ------------------------------------------------------------------ status

    def _loop_rate(self) -> float:
        return self.loop.stats().rate_hz if self.loop is not None else 0.0

    def counters(self) -> dict[str, int]:
        c = dict(self.counts)
        if self.loop is not None:
            c["overruns"] = self.loop.overruns
        c.update({f"frames_{k}": v for k, v in self.frame_gate.counts.items()})
        c["attitude_clock_resets"] = self.attitude_clock.resets
        c["gimbal_clock_resets"] = self.gimbal_clock.resets
        c["gimbal_probes"] = self.gimbal_tracker.probes
        c.update({f"pipeline_{k}": v for k, v in self.pipeline.counters.as_dict().items()})
        c.update({f"link_{k}": int(v) for k, v in self.link.counters().items()})
        c.update({f"camera_{k}": int(v) for k, v in self.camera.counters().items()})
        for name, sub in (("ugv", self.ugv_sub), ("frames", self.frame_sub)):
            if sub is not None:
                c.update({f"{name}_{k}": int(v) for k, v in sub.counters().items()})
        est = self.pipeline.last_estimate
        if est is not None:
            c.update({f"estimator_{k}": int(v) for k, v in est.counters.__dict__.items() if isinstance(v, int)})
        sp = self.link.setpoint_stats()
        c["setpoint_max_gap_ms"] = int(round(1e3 * sp.get("max_gap_s", 0.0)))
        if self.gc is not None:
            c.update(self.gc.counters())
        return c

    def notes(self) -> dict[str, str]:
        loop = np.asarray(self.loop_ms) if self.loop_ms else np.zeros(1)
        codes = list(self.supervisor.current.codes)
        if self._stalled_since is not None:
            codes.append("loop_stall")
        return {"loop_ms": f"p50 {np.percentile(loop, 50):.2f} p99 {np.percentile(loop, 99):.2f}",
                "mode": self.mode.value, "phase": self.sequencer.phase.value,
                "reason": self.supervisor.current.text[:200], "reasons": ",".join(codes)[:250],
                "error": (self.sequencer.error or "")[:200]}

    # ------------------------------------------------------------------ run

    def run(self, stop: threading.Event, duration_s: float | None = None) -> None:
        """Until ``stop`` (SIGINT/SIGTERM) or ``duration_s``: on a stop while flying, the land
        command is sent (the autopilot lands by itself) and the node exits within ~1 s."""
        threads = [threading.Thread(target=self.perception_loop, name="perception", daemon=True),
                   threading.Thread(target=self.sequencer.run, name="flight", daemon=True),
                   threading.Thread(target=self.watchdog_loop, name="watchdog", daemon=True)]
        for t in threads:
            t.start()
        self.loop = RateLoop(self.cfg.control.rate_hz, name=f"uav/{self.cfg.robot_id}")
        t_end = None if duration_s is None else self.clock() + duration_s

        def cycle() -> bool:
            self.step()
            done = stop.is_set() or (t_end is not None and self.clock() >= t_end)
            ph = self.sequencer.phase
            return not (done or ph in (Phase.LANDED, Phase.ABORTED) and not self.sequencer.streaming)

        try:
            with paced_gc(self.cfg.gc) as self.gc:  # after the threads have built their state
                self.loop.run(cycle, after_step=lambda: self.gc.after_cycle(busy=self.sequencer.streaming))
        finally:
            self._cycle_started = None  # the loop has ended: nothing for the watchdog to report
            ph = self.sequencer.phase
            if self.cfg.flight.land_on_exit and ph in (Phase.PRESTREAM, Phase.OFFBOARD, Phase.FOLLOW, Phase.TAKEOFF,
                                                       Phase.WAIT_PILOT):
                self.sequencer.request_land("the agent is stopping")
                self.sequencer._wait(lambda: self.sequencer.phase in (Phase.LANDING, Phase.LANDED, Phase.ABORTED),
                                     1.5, land_ends=False)
            self.stop.set()
            for t in threads:
                t.join(timeout=2.0)
            with self._status_lock:
                self.status.publish(self.clock())


def build_agent(cfg: UAVAgentConfig, transport: Transport, link=None, clock=time.time, injector=None):
    """The agent with its pipeline, camera, link and telemetry from ``cfg`` (the caller closes them
    through ``close_agent``); ``injector``: a ``uav_agent.fault_injection.UAVFaultInjector``
    (development only), installed in the controller."""
    from common.config import with_overrides
    from uav_agent.control.config import load_mpc_config
    from uav_agent.control.controllers import make_controller
    from uav_agent.estimation import load_estimator_config
    from uav_agent.mavlink.link import make_link
    from uav_agent.perception.camera import QueueCamera, QueueCameraConfig, make_camera
    from uav_agent.perception.setup import load_perception
    from uav_agent.pipeline import make_pipeline
    from uav_agent.telemetry import UAVTelemetry

    vehicle = cfg.vehicle()
    perception = load_perception(cfg.path(cfg.perception_config, "perception_config"))
    expected = perception.calibration.size
    if (vehicle.camera.width_px, vehicle.camera.height_px) != expected:
        raise NodeError(f"the calibration's image size {expected} differs from vehicle_config's camera "
                        f"({vehicle.camera.width_px}, {vehicle.camera.height_px})", ExitStatus.CONFIG_ERROR)
    mpc_cfg = load_mpc_config(cfg.path(cfg.control.mpc_config, "control.mpc_config")
                              if cfg.control.mpc_config else cfg.control.method)
    mpc_cfg = with_overrides(mpc_cfg, "control", step_budget_ms=cfg.control.step_budget_ms,
                             cold_step_budget_ms=cfg.control.cold_step_budget_ms)
    reference = ReferenceClock(_build_reference(cfg.control.reference))
    predictor = cfg.predictor.build(mpc_cfg.horizon, mpc_cfg.dt_s)
    controller = make_controller(cfg.control.method, reference, vehicle, predictor=predictor, cfg=mpc_cfg)
    pipeline = make_pipeline(controller, vehicle, "tags", 1.0 / cfg.control.rate_hz, cfg.control.ugv_history_s,
                             perception_setup=perception,
                             estimator_cfg=load_estimator_config(cfg.path(cfg.estimator_config, "estimator_config")))
    if isinstance(cfg.camera, ZenohCameraConfig):
        camera = QueueCamera(QueueCameraConfig(queue_size=cfg.camera.queue_size), expected)
    else:
        camera = make_camera(cfg.camera, expected, clock=clock)
    link = link if link is not None else make_link(cfg.link, clock=clock)
    tele = Telemetry(cfg.telemetry, node=f"{ROLE}/{cfg.robot_id}")
    utele = UAVTelemetry(tele, vehicle.camera, vehicle.gimbal) if tele.enabled else None
    if injector is not None:
        injector.install(controller)
    agent = UAVAgent(cfg, vehicle, transport, link, camera, pipeline, reference, utele, clock, injector=injector)
    agent._telemetry_core = tele
    return agent


def _build_reference(spec) -> Reference:
    return spec.build()


def main(cfg: UAVAgentConfig, duration_s: float | None = None, stop: threading.Event | None = None,
         inject_faults: str | None = None) -> ExitStatus:
    """Run the UAV agent until ``stop`` is set, ``duration_s`` (s) passes, or the flight ends.
    Returns OK (or FAILSAFE when the flight was aborted); raises ConfigError, TransportError,
    NodeError (the link) for ``common.node.run_node`` to report in one line. ``inject_faults``: a
    fault plan (``uav_agent.fault_injection``; refused unless this is a simulation)."""
    stop = stop or threading.Event()
    injector = _injector(cfg, inject_faults) if inject_faults is not None else None
    try:
        transport = open_transport(cfg.transport, identity=(ROLE, cfg.robot_id))
    except TransportError:
        raise
    agent = None
    try:
        transport.declare_liveliness(ROLE, cfg.robot_id)
        try:
            agent = build_agent(cfg, transport, injector=injector)
        except LinkError as err:
            raise NodeError(str(err), ExitStatus.DEVICE_ERROR) from None
        log.info("UAV agent %s: following %s, %s at %.0f Hz, link %s, camera %s", cfg.robot_id, cfg.ugv_id,
                 cfg.control.method, cfg.control.rate_hz, cfg.link.connection, cfg.camera.kind)
        agent.run(stop, duration_s)
        return ExitStatus.FAILSAFE if agent.sequencer.phase is Phase.ABORTED else ExitStatus.OK
    finally:
        if agent is not None:
            agent.link.close()
            agent.camera.close()
            agent._telemetry_core.close()
        transport.close()


def _injector(cfg: UAVAgentConfig, plan_path: str):
    """The fault injector of ``plan_path``; NodeError (CONFIG_ERROR) outside a simulation."""
    from uav_agent import fault_injection as fi

    why = fi.injection_refused(None, cfg.link.connection)
    if why is not None:
        raise NodeError(why, ExitStatus.CONFIG_ERROR)
    plan = fi.load_plan(plan_path)
    log.warning("FAULT INJECTION (simulation only): %s",
                ", ".join(f"{s.name}@{s.start_s:g}s+{s.duration_s:g}s" for s in plan.specs("uav")) or "none here")
    return fi.UAVFaultInjector(plan, fi.EventLog(fi.events_path(plan_path)))


def send_land(cfg: UAVAgentConfig, reason: str, wait_s: float = 2.0) -> bool:
    """``copa uav land``: publish a land command to this UAV's agent (needs the UAV's certificate:
    only it may command the UAV). True if an agent was subscribed to receive it."""
    from common.messages import UAVCommand

    transport = open_transport(cfg.transport, identity=(ROLE, cfg.robot_id))
    try:
        pub = transport.publisher(topic("uav_command"), cfg.robot_id)
        seen = pub.wait_for_subscribers(wait_s)
        pub.put(UAVCommand(stamp_s=time.time(), command="land", reason=reason))
        time.sleep(0.2)  # let the sample leave before the session closes
        return seen
    finally:
        transport.close()


__all__ = ["UAVAgent", "ReferenceClock", "build_agent", "main", "send_land"]
