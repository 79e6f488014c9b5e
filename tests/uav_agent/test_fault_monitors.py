"""The UAV agent's input monitors and fault responses (uav_agent.supervisor, pipeline.FrameGate,
fault_injection.UAVFaultInjector): each failing input is a reason code; frozen, repeated and stale
frames never reach the estimator; a late attitude is measured from the sender's clock; a gimbal
that ignores its commands is told from one that lags; the MPC's own fallback catches a non-finite
QP solution (shifted plan, then hover; every command finite and inside the envelope)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from common.config import load_vehicle
from common.interfaces import Observation, UGVMotion
from common.model import ModelParams, consistent_image_state
from common.reference import CircleReference
from uav_agent.config import FailsafeConfig
from uav_agent.control.controllers import make_controller
from uav_agent.fault_injection import EventLog, FaultPlan, UAVFaultInjector, parse_fault, plan_of
from uav_agent.perception.types import CameraFrame
from uav_agent.pipeline import FrameGate
from uav_agent.setpoint import SetpointLimits, sanitize
from uav_agent.supervisor import GimbalTracker, Mode, SenderClock, Supervisor, SupervisorInputs, assess

CFG = FailsafeConfig()


def inputs(**kw):
    base = dict(ugv_age_s=0.01, time_since_seen_s=0.0, mpc_status="ok", mpc_failure_s=0.0, no_state_s=0.0,
                fc_link_alive=True, flying=True)
    return SupervisorInputs(**{**base, **kw})


# ------------------------------------------------------------------------------------ supervisor


@pytest.mark.parametrize("kw, code", [
    ({"ugv_age_s": 0.25}, "ugv_stale"),
    ({"camera_age_s": 0.2}, "camera_silent"),
    ({"camera_verdict": "frozen"}, "camera_frozen"),
    ({"camera_verdict": "repeated"}, "camera_frozen"),
    ({"camera_verdict": "stale"}, "camera_stale"),
    ({"dead_reckoning": True}, "tag_missing"),
    ({"attitude_age_s": 0.25}, "autopilot_silent"),
    ({"attitude_delay_s": 0.2}, "attitude_delayed"),
    ({"gimbal_stuck": True}, "gimbal_stuck"),
    ({"mpc_status": "fallback_shift"}, "mpc_fallback"),
    ({"mpc_status": "fallback_hover"}, "mpc_fallback"),
    ({"time_since_seen_s": 1.5}, "target_lost"),
])
def test_each_failing_input_is_a_degraded_reason_with_its_code(kw, code):
    a = assess(inputs(**kw), CFG)
    assert a.mode is Mode.DEGRADED and a.codes == (code,) and len(a.reasons) == 1
    assert assess(inputs(), CFG) == assess(inputs(), CFG) and assess(inputs(), CFG).mode is Mode.NOMINAL


def test_a_lone_mpc_fallback_step_is_counted_not_a_degraded_state():
    # a step that ran out of its time budget flies its shifted plan: the mode does not flap on it
    n = CFG.mpc_fallback_steps
    assert n >= 2
    for status in ("fallback_shift", "fallback_hover"):
        assert assess(inputs(mpc_status=status, mpc_fallback_steps=1), CFG).mode is Mode.NOMINAL
        assert assess(inputs(mpc_status=status, mpc_fallback_steps=n - 1), CFG).mode is Mode.NOMINAL
        a = assess(inputs(mpc_status=status, mpc_fallback_steps=n), CFG)
        assert a.mode is Mode.DEGRADED and a.codes == ("mpc_fallback",)
    # the hover fallback's own clock still ends in failsafe
    a = assess(inputs(mpc_status="fallback_hover", mpc_fallback_steps=1, mpc_failure_s=1.5), CFG)
    assert a.mode is Mode.FAILSAFE and a.codes == ("mpc_failing",)


@pytest.mark.parametrize("kw, text", [
    ({"camera_age_s": 0.2}, "no camera frame for 0.20 s"),
    ({"camera_age_s": math.inf}, "no camera frame yet"),
    ({"ugv_age_s": 0.25}, "no UGV motion for 0.25 s"),
    ({"ugv_age_s": math.inf}, "no UGV motion yet"),
    ({"attitude_age_s": math.inf}, "no attitude yet"),
])
def test_a_silent_input_says_for_how_long_or_that_it_never_came(kw, text):
    assert assess(inputs(**kw), CFG).reasons == (text,)


@pytest.mark.parametrize("kw, code", [
    ({"fc_link_alive": False}, "fc_link_lost"),
    ({"mpc_failure_s": 1.5}, "mpc_failing"),
    ({"no_state_s": 2.5}, "no_state"),
    ({"time_since_seen_s": 9.0}, "target_lost"),
])
def test_failsafe_reasons_while_flying(kw, code):
    a = assess(inputs(**kw), CFG)
    assert a.mode is Mode.FAILSAFE and code in a.codes


def test_a_silent_autopilot_is_not_reported_twice_once_the_link_is_lost():
    a = assess(inputs(fc_link_alive=False, attitude_age_s=5.0), CFG)
    assert a.codes == ("fc_link_lost",)


def test_a_reason_is_raised_at_once_and_held_a_moment_before_it_clears():
    sup = Supervisor(CFG)
    assert sup.update(inputs(), 0.0) is None
    a = sup.update(inputs(ugv_age_s=0.3), 1.0)
    assert a is not None and a.codes == ("ugv_stale",)
    assert sup.update(inputs(), 1.1) is None and sup.current.mode is Mode.DEGRADED  # held
    a = sup.update(inputs(), 1.0 + CFG.reason_hold_s + 0.01)
    assert a is not None and a.mode is Mode.NOMINAL
    # without a clock (a host without one) nothing is held
    sup2 = Supervisor(CFG)
    sup2.update(inputs(ugv_age_s=0.3))
    assert sup2.update(inputs()).mode is Mode.NOMINAL


def test_a_latched_failsafe_keeps_its_reasons_and_still_reports_new_ones():
    sup = Supervisor(CFG)
    sup.update(inputs(no_state_s=3.0), 0.0)
    a = sup.update(inputs(ugv_age_s=0.5), 0.1)
    assert a.mode is Mode.FAILSAFE and a.codes == ("no_state", "ugv_stale")
    assert sup.update(inputs(), 5.0).mode is Mode.FAILSAFE
    sup.reset()
    assert sup.update(inputs(), 6.0) is None and sup.current.mode is Mode.NOMINAL


# ------------------------------------------------------------------------------------ monitors


def test_the_sender_clock_measures_lateness_from_the_quickest_recent_delivery():
    c = SenderClock(window_s=5.0)
    rng = np.random.default_rng(0)
    for k in range(200):  # 100 Hz, 2-6 ms transport latency, a clock offset of 1000 s
        t = 0.01 * k
        assert c.update(1000.0 + t + 0.002 + 0.004 * rng.random(), t) < 0.005
    assert c.update(1000.0 + 2.0 + 0.2 + 0.003, 2.0) == pytest.approx(0.2, abs=0.005)  # 200 ms late
    # a lateness that lasts longer than the window becomes the new normal
    for k in range(700):
        t = 2.01 + 0.01 * k
        d = c.update(1000.0 + t + 0.203, t)
    assert d < 0.005
    # a reboot (the sender's clock back to 0) starts over instead of reading as a huge lateness
    assert c.update(5000.0, 0.0) == 0.0 and c.resets == 1


def test_the_sender_clock_stamps_a_message_at_the_time_it_describes():
    """The agent fuses attitude and gimbal feedback at stamp(), not at their arrival: whatever the
    latency of each message, its stamp is its send time on our clock plus the quickest latency."""
    c = SenderClock(window_s=5.0)
    rng = np.random.default_rng(1)
    errs = []
    for k in range(500):  # 100 Hz, latency 2-40 ms (a loaded receiver), clocks 1000 s apart
        t = 0.01 * k
        recv = 1000.0 + t + 0.002 + 0.038 * rng.random() ** 2
        errs.append(c.stamp(recv, t) - (1000.0 + t))
    errs = np.array(errs[100:])  # once the window holds a quick delivery
    assert np.all(errs >= 0.0) and np.all(errs < 0.003), (errs.min(), errs.max())
    assert np.mean(np.abs(errs)) < 0.5 * 0.038 / 3  # far below the mean latency (~15 ms)


def run_gimbal(tracker, rate_of_t, moves, seconds=1.0, tau=0.03, fb_latency=0.02, probe=False):
    """A first-order servo fed the rate commands (or jammed; moves may be a function of t),
    feedback at 50 Hz with latency. rate_of_t(t) or, with probe, rate_of_t(t, angle) plus the
    tracker's probe, as the node sends it."""
    angle = rate = 0.0
    verdicts = []
    hist = []
    for k in range(int(seconds / 0.01)):
        t = 0.01 * k
        if probe:
            p = tracker.probe(t)
            cmd = rate_of_t(t, angle) + p
            tracker.command(t, cmd, p)
        else:
            cmd = rate_of_t(t)
            tracker.command(t, cmd)
        if moves(t) if callable(moves) else moves:
            rate += (cmd - rate) * (1 - math.exp(-0.01 / tau))
            angle += rate * 0.01
        hist.append((t, angle))
        if k % 2 == 0:
            ts = t - fb_latency
            past = [a for tt, a in hist if tt <= ts]
            if past:
                tracker.feedback(ts, past[-1])
        verdicts.append(tracker.stuck(t))
    return verdicts


def tracker(probe=False):
    kw = dict(probe_rate_rad_s=CFG.gimbal_probe_rate_rad_s, probe_half_period_s=CFG.gimbal_probe_half_period_s,
              probe_after_s=CFG.gimbal_probe_after_s) if probe else {}
    return GimbalTracker(CFG.gimbal_window_s, CFG.gimbal_lag_s, CFG.gimbal_min_motion_rad, CFG.gimbal_follow_ratio,
                         **kw)


@pytest.mark.parametrize("rate", [lambda t: 0.2, lambda t: 0.4 * math.sin(6 * t), lambda t: 0.5 * (-1) ** int(4 * t)])
def test_a_gimbal_that_follows_its_commands_is_never_called_stuck(rate):
    assert not any(run_gimbal(tracker(), rate, moves=True))


def test_a_jammed_gimbal_is_called_stuck_within_a_window_and_a_lag_of_being_asked_to_move():
    v = run_gimbal(tracker(), lambda t: 0.2, moves=False)
    first = v.index(True) * 0.01
    assert first <= CFG.gimbal_window_s + CFG.gimbal_lag_s + 0.1
    assert all(v[v.index(True):])
    # asked for nothing, a jammed gimbal cannot be told: no verdict
    assert not any(run_gimbal(tracker(), lambda t: 0.0, moves=False))


def frame(stamp, image):
    return CameraFrame(stamp_s=stamp, image=image, seq=int(stamp * 30))


def test_the_frame_gate_lets_only_new_fresh_frames_through():
    rng = np.random.default_rng(0)
    g = FrameGate(max_age_s=0.3)
    a, b = (rng.integers(0, 255, (48, 64), dtype=np.uint8) for _ in range(2))
    assert g.check(frame(1.0, a), 1.05) == "ok"
    assert g.check(frame(1.0, a), 1.06) == "repeated"  # the same frame again
    assert g.check(frame(0.9, b), 1.07) == "repeated"  # an older one
    assert g.check(frame(1.1, a.copy()), 1.15) == "ok"  # new stamp, but the previous frame was b
    assert g.check(frame(1.2, a.copy()), 1.25) == "frozen"  # the same pixels under a new stamp
    assert g.check(frame(1.3, b), 1.7) == "stale"
    assert g.check(frame(1.8, b.copy() ^ 1), 1.85) == "ok"
    assert g.counts == {"ok": 3, "repeated": 2, "stale": 1, "frozen": 1}


# ------------------------------------------------------------------------------------ injected MPC failure


def test_a_non_finite_qp_solution_is_answered_by_the_shifted_plan_then_hover_never_a_nan(tmp_path):
    vehicle = load_vehicle()
    params = ModelParams.from_config(vehicle.camera, vehicle.gimbal)
    ctl = make_controller("copa", CircleReference(radius_m=1.0, rate_rad_s=0.5, height_m=2.0), vehicle)
    inj = UAVFaultInjector(plan_of([parse_fault("mpc-nan:0.5:0.5")]), EventLog(tmp_path / "ev.jsonl"))
    inj.install(ctl)
    inj.start(0.0)
    limits = SetpointLimits.from_vehicle(vehicle, 0.01)
    x = consistent_image_state(np.array([0.5, -0.8, 2.0, 0, 0, 0, 1, 0, 0, 0, 0, 0, 0.0]), params)
    statuses = []
    for k in range(150):
        t = 0.01 * k
        inj.before_step(t, clock=lambda: t)
        cmd = ctl.step(Observation(t, x.copy(), True, (UGVMotion(t, 1.0, 0.0, 0.0),)))
        res = sanitize(cmd, limits, float(x[-1]))
        assert not res.nonfinite and np.isfinite([cmd.thrust_m_s2, *cmd.omega_B, cmd.gimbal_rate]).all()
        statuses.append(cmd.status)
    during = statuses[50:100]
    n_shift = ctl.cfg.max_shift_fallbacks
    assert during[:n_shift] == ["fallback_shift"] * n_shift
    assert set(during[n_shift:]) == {"fallback_hover"}
    assert statuses[:50].count("ok") >= 45 and statuses[-10:] == ["ok"] * 10  # before and after: solved


def test_the_loop_stall_blocks_the_cycle_once_and_logs_both_ends(tmp_path):
    slept = []
    inj = UAVFaultInjector(FaultPlan.model_validate({"faults": [{"name": "uav-loop-stall", "start_s": 1.0,
                                                                 "duration_s": 0.3}]}),
                           EventLog(tmp_path / "ev.jsonl"), sleep=slept.append)
    inj.start(10.0)
    for t in (10.5, 11.0, 11.01, 12.0):
        inj.before_step(t, clock=lambda: 0.0)
    assert slept == [0.3]
    assert [e for e in (tmp_path / "ev.jsonl").read_text().splitlines() if "uav-loop-stall" in e].__len__() == 2


HOLD = {"still": lambda t, a: 0.0, "holding its angle": lambda t, a: -5.0 * a}  # what the controller asks


@pytest.mark.parametrize("own", HOLD.values(), ids=HOLD.keys())
def test_a_gimbal_asked_to_hold_still_is_probed_and_a_jam_shows_within_250_ms(own):
    assert CFG.gimbal_probe_rate_rad_s > 0.0
    # healthy: the probe moves it (a ripple of ~0.02 rad) and it is never called stuck
    tr = tracker(probe=True)
    assert not any(run_gimbal(tr, own, moves=True, seconds=3.0, probe=True)) and tr.probes >= 1
    # without the probe the same jam is never seen
    assert not any(run_gimbal(tracker(), lambda t: own(t, 0.0), moves=lambda t: t < 1.0, seconds=3.0))
    for t_jam in (1.0, 1.03, 1.07, 1.11, 1.16):  # wherever the jam falls in the probe's cycle
        v = run_gimbal(tracker(probe=True), own, moves=lambda t: t < t_jam, seconds=3.0, probe=True)
        assert not any(v[:int(t_jam / 0.01)])
        first = v.index(True) * 0.01
        assert first - t_jam <= 0.25, (t_jam, first)
        assert all(v[v.index(True):])


def test_no_probe_while_the_controller_moves_the_gimbal_enough_to_judge():
    tr = tracker(probe=True)
    for k in range(300):
        t = 0.01 * k
        assert tr.probe(t) == 0.0 or t < CFG.gimbal_window_s + CFG.gimbal_probe_after_s + 0.01
        tr.command(t, 0.3 * math.copysign(1.0, math.sin(2.0 * t)))
    assert tr.probe(3.0) == 0.0
