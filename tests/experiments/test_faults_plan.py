"""The fault matrix's pure parts: the NAME[:START_S[:DURATION_S]] option, the plan file, the
schedule each injecting process runs, the simulation-only guard, and the scoring of a run from a
synthetic timeline (detection time per signal, recovery, setpoint gaps, the forged publisher's
effect, the targets)."""

from __future__ import annotations

import json

import pytest

from common.config import ConfigError
from experiments.faults import rejected_messages, summarize
from experiments.faults.score import (
    Timeline,
    Window,
    detection,
    forged_effect,
    gap_outside_allowed_ms,
    recovery,
    score_faults,
    targets,
    windows_from_events,
)
from uav_agent.fault_injection import (
    DEFAULT_START_S,
    FAULTS,
    EventLog,
    FaultSchedule,
    FaultSpec,
    events_path,
    injection_refused,
    load_plan,
    parse_fault,
    read_events,
    write_plan,
)

# ------------------------------------------------------------------------------------ plan


def test_a_fault_option_takes_defaults_for_what_it_omits():
    assert parse_fault("camera-drop") == FaultSpec("camera-drop", DEFAULT_START_S, FAULTS["camera-drop"].default_duration_s)
    assert parse_fault("mpc-nan:3") == FaultSpec("mpc-nan", 3.0, FAULTS["mpc-nan"].default_duration_s)
    assert parse_fault("gimbal-stuck:2.5:4") == FaultSpec("gimbal-stuck", 2.5, 4.0)
    assert parse_fault("gimbal-stuck::4") == FaultSpec("gimbal-stuck", DEFAULT_START_S, 4.0)
    assert parse_fault("fc-link-loss:1:2").end_s == 3.0


@pytest.mark.parametrize("text, what", [
    ("bogus", "unknown fault"), ("camera-drop:x", "START_S"), ("camera-drop:-1", "START_S"),
    ("camera-drop:1:0", "DURATION_S"), ("camera-drop:1:nan", "DURATION_S"), ("camera-drop:inf", "START_S"),
    ("camera-drop:1:2:3", "expected NAME"),
])
def test_a_bad_fault_option_is_one_line_naming_the_part(text, what):
    with pytest.raises(ValueError, match=what):
        parse_fault(text)


def test_every_fault_has_a_side_and_all_but_the_forged_publisher_a_detection_signal():
    assert {k.side for k in FAULTS.values()} == {"demo", "vehicle", "uav"}
    assert [n for n, k in FAULTS.items() if k.signal is None] == ["forged-publisher"]
    assert [n for n, k in FAULTS.items() if not k.transient] == ["fc-link-loss"]


def test_the_plan_file_round_trips_and_splits_by_side(tmp_path):
    specs = [parse_fault("camera-drop:2"), parse_fault("mpc-nan:4"), parse_fault("ugv-link-loss:6:2")]
    plan = load_plan(write_plan(tmp_path / "plan.json", specs))
    assert plan.specs() == specs
    assert [s.name for s in plan.specs("vehicle")] == ["camera-drop"]
    assert [s.name for s in plan.specs("uav")] == ["mpc-nan"]
    assert events_path(tmp_path / "plan.json") == tmp_path / "plan.events.jsonl"


@pytest.mark.parametrize("content, what", [
    ("not json", "not JSON"),
    (json.dumps({"faults": [{"name": "bogus", "start_s": 1, "duration_s": 1}]}), "name"),
    (json.dumps({"faults": [{"name": "mpc-nan", "start_s": 1, "duration_s": -1}]}), "duration_s"),
    (json.dumps({"faults": [], "extra": 1}), "extra"),
])
def test_a_bad_plan_file_is_a_config_error_naming_the_field(tmp_path, content, what):
    p = tmp_path / "plan.json"
    p.write_text(content)
    with pytest.raises(ConfigError, match=what):
        load_plan(p)
    with pytest.raises(ConfigError, match="fault plan"):
        load_plan(tmp_path / "missing.json")


def test_the_schedule_starts_and_ends_each_fault_once_and_logs_the_wall_times(tmp_path):
    log = EventLog(tmp_path / "ev.jsonl")
    sch = FaultSchedule([FaultSpec("camera-drop", 1.0, 0.5), FaultSpec("camera-freeze", 1.2, 1.0)], log)
    assert sch.update(100.0) == [] and not sch.active("camera-drop")  # no origin yet: nothing runs
    sch.start(100.0)
    sch.start(200.0)  # the first origin wins
    assert sch.update(100.9) == []
    assert [(s.name, e) for s, e in sch.update(101.0)] == [("camera-drop", "start")]
    assert sch.active("camera-drop") and not sch.active("camera-freeze")
    assert [(s.name, e) for s, e in sch.update(101.6)] == [("camera-drop", "end"), ("camera-freeze", "start")]
    assert [(s.name, e) for s, e in sch.update(105.0)] == [("camera-freeze", "end")]
    assert sch.update(106.0) == []
    ev = read_events(tmp_path / "ev.jsonl")
    assert [(e["name"], e["event"], e["wall_s"]) for e in ev] == [
        ("origin", "origin", 100.0), ("camera-drop", "start", 101.0), ("camera-drop", "end", 101.6),
        ("camera-freeze", "start", 101.6), ("camera-freeze", "end", 105.0)]


def test_a_torn_event_log_line_is_skipped(tmp_path):
    p = tmp_path / "ev.jsonl"
    p.write_text('{"name": "mpc-nan", "event": "start", "wall_s": 1.0}\n{"name": "mpc-na')
    assert len(read_events(p)) == 1
    assert read_events(tmp_path / "none.jsonl") == []


def test_agent_side_injection_is_refused_outside_a_simulation():
    assert injection_refused({}, "udpin:127.0.0.1:14540") is not None
    assert injection_refused({"COPA_SIMULATION": "0"}, "udpin:127.0.0.1:14540") is not None
    assert injection_refused({"COPA_SIMULATION": "1"}, "serial:/dev/ttyTHS1:921600") is not None
    assert injection_refused({"COPA_SIMULATION": "1"}, "udpin:10.0.0.2:14540") is not None
    assert injection_refused({"COPA_SIMULATION": "1"}, "udpin:127.0.0.1:14540") is None


# ------------------------------------------------------------------------------------ scoring

T0 = 1000.0  # wall clock of the synthetic run


def status(t, *codes):
    return (T0 + t, frozenset(codes))


def timeline(statuses, modes, truth, counters=(), agent_gaps=None):
    return Timeline([status(t, *c) for t, *c in statuses], [(T0 + t, m, p) for t, m, p in modes],
                    [(T0 + t, v, g, pm) for t, v, g, pm in truth], [(T0 + t, c) for t, c in counters],
                    None if agent_gaps is None else [(T0 + t, g) for t, g in agent_gaps])


def nominal_run(t_end=20.0, dt=0.02):
    n = int(t_end / dt)
    modes = [(i * dt, "nominal", "follow") for i in range(n)]
    truth = [(i * dt, True, 0.01, "OFFBOARD") for i in range(n)]
    return modes, truth


def test_detection_is_the_first_status_with_the_signal_after_the_start():
    modes, truth = nominal_run()
    modes = [(t, "degraded" if 5.2 <= t < 6.4 else m, p) for t, m, p in modes]
    tl = timeline([(0.0,), (5.19, "ugv_stale"), (6.4,)], modes, truth)
    w = Window("ugv-link-loss", 5.0, 1.0, T0 + 5.0, T0 + 6.0)
    d = detection(w, tl, "ugv_stale", T0 + 20)
    assert d["detected_after_ms"] == pytest.approx(190.0)
    assert not d["signal_already_on"]
    assert d["mode_after_ms"] == pytest.approx(200.0, abs=20.0)
    # another signal does not count
    assert detection(w, tl, "camera_silent", T0 + 20)["detected_after_ms"] is None


def test_a_signal_already_on_at_the_start_counts_as_detected_at_once_and_says_so():
    modes, truth = nominal_run()
    tl = timeline([(0.0,), (4.0, "camera_silent"), (9.0,)], modes, truth)
    d = detection(Window("camera-drop", 5.0, 1.0, T0 + 5.0, T0 + 6.0), tl, "camera_silent", T0 + 20)
    assert d["detected_after_ms"] == 0.0 and d["signal_already_on"]


def test_recovery_needs_visibility_within_3_s_and_nominal_again_while_offboard():
    modes, truth = nominal_run()
    truth = [(t, not (5.0 <= t < 7.5), g, pm) for t, _, g, pm in truth]  # visible again 1.5 s after the end
    modes = [(t, "degraded" if 5.0 <= t < 8.0 else m, p) for t, m, p in modes]
    tl = timeline([(0.0,)], modes, truth)
    r = recovery(Window("camera-drop", 5.0, 1.0, T0 + 5.0, T0 + 6.0), tl, T0 + 20)
    assert r["visible_after_ms"] == pytest.approx(1500.0, abs=25.0)
    assert r["nominal_after_ms"] == pytest.approx(2000.0, abs=25.0)
    assert r["recovered"]
    late = [(t, not (5.0 <= t < 9.5), g, pm) for t, v, g, pm in truth]  # 3.5 s: too late
    assert not recovery(Window("camera-drop", 5.0, 1.0, T0 + 5.0, T0 + 6.0), timeline([(0.0,)], modes, late),
                        T0 + 20)["recovered"]
    # nominal again only while the vehicle is out of OFFBOARD (its failsafe holds it): not recovered
    held = [(t, v, g, "AUTO.LOITER" if t >= 5.0 else pm) for t, v, g, pm in truth]
    r = recovery(Window("fc-link-loss", 5.0, 1.0, T0 + 5.0, T0 + 6.0), timeline([(0.0,)], modes, held), T0 + 20)
    assert r["nominal_after_ms"] is None and not r["recovered"]


def test_windows_pair_each_start_with_its_end_across_logs_in_any_order():
    ev = [{"name": "mpc-nan", "event": "end", "wall_s": 12.3, "start_s": 2, "duration_s": 0.3},
          {"name": "origin", "event": "origin", "wall_s": 10.0},
          {"name": "ugv-agent-kill", "event": "start", "wall_s": 15.0, "start_s": 5, "duration_s": 1},
          {"name": "mpc-nan", "event": "start", "wall_s": 12.0, "start_s": 2, "duration_s": 0.3},
          {"name": "vehicle", "event": "counters", "wall_s": 20.0, "counters": {}}]
    ws = windows_from_events(ev)
    assert [(w.name, w.t_start, w.t_end) for w in ws] == [("mpc-nan", 12.0, 12.3), ("ugv-agent-kill", 15.0, None)]


def test_a_whole_run_scores_each_fault_and_judges_the_targets():
    modes, truth = nominal_run(30.0)
    truth = [(t, v, 0.35 if abs(t - 12.4) < 0.01 else (0.15 if abs(t - 20.0) < 0.01 else g), pm)
             for t, v, g, pm in truth]  # a 350 ms gap in the stall's window, a 150 ms one outside
    statuses = [(0.0,), (5.21, "ugv_stale"), (6.5,), (12.11, "loop_stall"), (12.5,)]
    agent = [(float(k), 0.012) for k in range(30)] + [(12.6, 0.31), (21.0, 0.13)]  # per status: since the last
    tl = timeline(statuses, modes, truth, agent_gaps=sorted(agent))
    ev = [{"name": "ugv-link-loss", "event": "start", "wall_s": T0 + 5.0, "start_s": 5, "duration_s": 1},
          {"name": "ugv-link-loss", "event": "end", "wall_s": T0 + 6.0, "start_s": 5, "duration_s": 1},
          {"name": "uav-loop-stall", "event": "start", "wall_s": T0 + 12.0, "start_s": 12, "duration_s": 0.3},
          {"name": "uav-loop-stall", "event": "end", "wall_s": T0 + 12.3, "start_s": 12, "duration_s": 0.3}]
    faults = score_faults(ev, tl, T0 + 30)
    assert [f["name"] for f in faults] == ["ugv-link-loss", "uav-loop-stall"]
    assert faults[0]["detected_after_ms"] == pytest.approx(210.0) and faults[0]["recovered"]
    assert faults[1]["detected_after_ms"] == pytest.approx(110.0)
    assert faults[1]["setpoint_max_gap_ms"] == pytest.approx(310.0)  # as sent
    assert faults[1]["vehicle_setpoint_max_gap_ms"] == pytest.approx(350.0)  # as received
    ws = windows_from_events(ev)
    assert gap_outside_allowed_ms(tl, ws, T0 + 30, "vehicle") == pytest.approx(150.0)  # the stall's is allowed
    gap_out = gap_outside_allowed_ms(tl, ws, T0 + 30)
    assert gap_out == pytest.approx(130.0)
    t = targets(faults, 0, 0, gap_out)  # 130 ms outside the stall: missed
    assert t["detected_within_250ms"] and t["transient_recovered"] and t["zero_bad_setpoints"]
    assert not t["gap_within_100ms"]
    assert not targets(faults, 1, 0, 0.0)["zero_bad_setpoints"]
    slow = [dict(faults[0], detected_after_ms=260.0), faults[1]]
    assert not targets(slow, 0, 0, 0.0)["detected_within_250ms"]


def test_the_forged_publisher_had_no_effect_when_the_agent_saw_no_extra_ugv_messages_and_kept_following():
    modes, truth = nominal_run(20.0)
    counters = [(4.0, {"ugv_received": 200, "ugv_seq_errors": 0}), (8.0, {"ugv_received": 400, "ugv_seq_errors": 0})]
    tl = timeline([(0.0,)], modes, truth, counters)
    w = Window("forged-publisher", 5.0, 2.0, T0 + 5.0, T0 + 7.0)
    assert forged_effect(w, tl)["effect"] == "none"
    doubled = [(4.0, {"ugv_received": 200, "ugv_seq_errors": 0}), (8.0, {"ugv_received": 600, "ugv_seq_errors": 3})]
    assert forged_effect(w, timeline([(0.0,)], modes, truth, doubled))["effect"] != "none"
    landed = [(t, m, "landing" if t > 6.0 else p) for t, m, p in modes]
    assert forged_effect(w, timeline([(0.0,)], landed, truth, counters))["left_follow"]


def test_rejected_messages_sum_the_rejection_counters_of_every_agent():
    r = rejected_messages({"uav": {"ugv_decode_errors": 2, "ugv_stamp_errors": 1, "frames_frozen": 3,
                                   "frames_ok": 100, "link_bad_crc": 4, "setpoints": 7},
                           "ugv": {"encoders_seq_errors": 5, "published": 9}})
    assert r["total"] == 15
    assert set(r["by_counter"]) == {"uav.ugv_decode_errors", "uav.ugv_stamp_errors", "uav.frames_frozen",
                                    "uav.link_bad_crc", "ugv.encoders_seq_errors"}


def test_summarize_reads_the_event_logs_and_the_vehicles_counters(tmp_path):
    from types import SimpleNamespace as NS

    log = EventLog(tmp_path / "a.events.jsonl")
    log.write("camera-drop", "start", T0 + 5.0, start_s=5.0, duration_s=1.0)
    log.write("camera-drop", "end", T0 + 6.0, start_s=5.0, duration_s=1.0)
    log.write("vehicle", "counters", T0 + 9.0, counters={"vehicle_setpoints_out_of_envelope": 0,
                                                         "vehicle_setpoints_rejected": 0})
    truth = [NS(stamp_s=T0 + i * 0.02, visible=True, offboard_setpoint_gap_max_s=0.01, mode="OFFBOARD")
             for i in range(500)]
    est = [NS(stamp_s=T0 + i * 0.02, mode="nominal", phase="follow") for i in range(500)]
    st = [NS(stamp_s=T0 + 5.16, notes={"reasons": "camera_silent"},
             counters={"pipeline_nonfinite_setpoints": 0, "setpoint_gap_recent_ms": 12}),
          NS(stamp_s=T0 + 6.2, notes={"reasons": ""},
             counters={"pipeline_nonfinite_setpoints": 0, "setpoint_gap_recent_ms": 15})]
    out = summarize([tmp_path / "a.events.jsonl"], truth, est, st, [], T0 + 10.0)
    assert out["faults"][0]["detected_after_ms"] == pytest.approx(160.0)
    assert out["nonfinite_setpoints"] == 0 and out["envelope_violations"] == 0
    assert out["targets"]["detected_within_250ms"] and out["agent_setpoint_max_gap_ms"] == pytest.approx(15.0)
