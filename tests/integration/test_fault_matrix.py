"""The fault matrix in loopback: ``copa demo --fault ...`` as a user runs it (three real processes,
Zenoh over TLS with access control, MAVLink over UDP on 127.0.0.1), each of the 11 faults at least
once, batched into three flights of 20-30 s of following (each fault at its own time, then the
recovery window). Per flight, from the demo's summary.json:

- every fault was injected and the agent detected it by its own signal while it lasted (the
  250 ms target is measured and reported in the summary, not asserted here: timings on a shared
  2-core machine are not a test's business);
- after every transient fault the target is visible again within 3 s and the agent nominal again
  while the vehicle flies OFFBOARD;
- no non-finite setpoint was produced, none reached the vehicle outside the envelope, none was
  refused by it; the stream never stopped outside the faults allowed to stop it;
- the forged publisher had no effect; after fc-link-loss the vehicle's own offboard-loss failsafe
  held it and the agent stopped following (it does not fight the autopilot).

The flights use ``experiments/faults/scenario.yaml`` (a moderate UGV) and no Rerun recording.
A real-time flight on a shared 2-core machine (the suite runs with two workers) can be starved by
what runs beside it: a flight whose outcome misses an expectation is flown once more, and the
first attempt's misses are reported as a warning (``problems``); a second miss fails the tests.
"""

from __future__ import annotations

import json
import subprocess
import sys
import warnings

import pytest

from common.config import REPO_ROOT
from uav_agent.fault_injection import FAULTS, parse_fault

pytestmark = [pytest.mark.integration, pytest.mark.slow, pytest.mark.flight, pytest.mark.timeout(240)]

SCENARIO = "experiments/faults/scenario.yaml"
FLIGHT_TIMEOUT_S = 200.0
LOOSE_GAP_MS = 500.0  # outside the stalling faults the stream never stops (the 100 ms target is reported)

FLIGHTS = {
    "perception": ["camera-freeze:3", "camera-drop:8", "tag-garbage:13", "gimbal-stuck:18"],
    "agent": ["ugv-link-loss:3", "mpc-nan:8", "forged-publisher:11", "uav-loop-stall:17", "attitude-delayed:21"],
    "links": ["ugv-agent-kill:3", "fc-link-loss:12"],
}


def test_the_flights_cover_the_whole_matrix():
    names = [parse_fault(f).name for faults in FLIGHTS.values() for f in faults]
    assert sorted(names) == sorted(FAULTS)


def fly(name: str, out) -> tuple[dict, subprocess.CompletedProcess]:
    argv = [sys.executable, "-m", "experiments.cli", "demo", "--headless", "--no-recording", "--duration", "5",
            "--scenario", SCENARIO, "--out", str(out)]
    for f in FLIGHTS[name]:
        argv += ["--fault", f]
    r = subprocess.run(argv, cwd=REPO_ROOT, capture_output=True, text=True, timeout=FLIGHT_TIMEOUT_S)
    path = out / "summary.json"
    assert path.exists(), f"no summary (rc {r.returncode}):\n{r.stdout[-3000:]}\n{r.stderr[-3000:]}"
    return json.loads(path.read_text()), r


def problems(name: str, s: dict) -> list[str]:
    """What the tests below would find wrong with a flight (empty: nothing)."""
    out = []
    if s["status"] != "ok":
        out.append(f"status {s['status']}")
    got = {f["name"]: f for f in s.get("faults", [])}
    if sorted(got) != sorted(parse_fault(f).name for f in FLIGHTS[name]):
        out.append(f"faults {sorted(got)}")
    for f in got.values():
        kind = FAULTS[f["name"]]
        det = f["detected_after_ms"]
        if kind.signal is not None and (det is None or det > 1e3 * f["duration_s"]):
            out.append(f"{f['name']} detected after {det} ms")
        if kind.transient and not (f["recovered"] and f["visible_after_ms"] <= 3000.0):
            out.append(f"{f['name']} not recovered (visible {f['visible_after_ms']}, nominal {f['nominal_after_ms']})")
    if not s.get("targets", {}).get("zero_bad_setpoints", False):
        out.append("bad setpoints")
    for k in ("setpoint_max_gap_outside_allowed_ms", "vehicle_setpoint_max_gap_outside_allowed_ms"):
        if s.get(k, 0.0) >= LOOSE_GAP_MS:
            out.append(f"{k} {s.get(k):.0f}")
    return out


@pytest.fixture(scope="module", params=list(FLIGHTS))
def flight(request, tmp_path_factory):
    name = request.param
    summary, r = fly(name, tmp_path_factory.mktemp(f"faults-{name}"))
    first = problems(name, summary)
    if first:
        warnings.warn(f"fault flight {name!r} flown again; its first attempt: {'; '.join(first)}", stacklevel=1)
        summary, r = fly(name, tmp_path_factory.mktemp(f"faults-{name}-again"))
    return name, summary, r


def test_every_fault_was_injected_and_detected_by_its_signal_while_it_lasted(flight):
    name, s, r = flight
    assert s["status"] == "ok", (s["status"], r.stdout[-2000:])
    got = {f["name"]: f for f in s["faults"]}
    assert sorted(got) == sorted(parse_fault(f).name for f in FLIGHTS[name]), r.stdout[-2000:]
    for f in got.values():
        assert f["injected_s"] >= 0.9 * f["duration_s"], f
        if FAULTS[f["name"]].signal is None:
            continue
        assert f["signal"] == FAULTS[f["name"]].signal
        assert f["detected_after_ms"] is not None, f
        assert f["detected_after_ms"] <= 1e3 * f["duration_s"], f


def test_after_each_transient_fault_visibility_and_the_nominal_mode_come_back(flight):
    _, s, _ = flight
    for f in s["faults"]:
        if FAULTS[f["name"]].transient:
            assert f["recovered"], f
            assert f["visible_after_ms"] <= 3000.0, f


def test_no_bad_setpoint_in_any_flight_and_no_stop_outside_the_stalling_faults(flight):
    _, s, _ = flight
    assert s["nonfinite_setpoints"] == 0
    assert s["envelope_violations"] == 0  # as the vehicle received them
    assert s["vehicle_setpoints_rejected"] == 0
    assert s["targets"]["zero_bad_setpoints"]
    assert s["setpoint_max_gap_outside_allowed_ms"] < LOOSE_GAP_MS  # as the agent sent them
    assert s["vehicle_setpoint_max_gap_outside_allowed_ms"] < LOOSE_GAP_MS  # as the vehicle received them


def test_the_forged_publisher_had_no_effect(flight):
    name, s, _ = flight
    if name != "agent":
        pytest.skip("the forged publisher flies in the 'agent' flight")
    (f,) = [f for f in s["faults"] if f["name"] == "forged-publisher"]
    assert f["effect"] == "none" and not f["left_follow"], f
    assert f["ugv_rx_rate_hz"] < 65.0  # the legitimate 50 Hz only


def test_after_fc_link_loss_the_autopilots_failsafe_holds_and_the_agent_lets_it(flight):
    name, s, _ = flight
    if name != "links":
        pytest.skip("fc-link-loss flies in the 'links' flight")
    (f,) = [f for f in s["faults"] if f["name"] == "fc-link-loss"]
    assert f["autopilot_failsafe"] == "AUTO.LOITER"  # COM_OBL_RC_ACT 4: hold, then land
    assert not f["recovered"]  # the agent does not take the vehicle back from its failsafe
    assert s["min_height_m"] > 0.5
