"""Loopback integration of the whole UAV side: ``copa sim vehicle``, ``copa ugv`` and ``copa uav`` as
three processes on 127.0.0.1 (``experiments.loopback.LoopbackFlight``: Zenoh over TLS with mutual
authentication and access control from a fresh PKI, MAVLink 2 over real UDP), the agent flying on
rendered camera frames (AprilTag bundle -> estimator -> TCN -> MPC), each process recording its
Rerun telemetry to its own .rrd.

One flight of ``FOLLOW_S`` seconds of following on ``SCENARIO`` (the agent arms, takes off, finds the
bundle, prestreams and requests OFFBOARD itself; the simulated UGV starts when OFFBOARD begins, so
every run follows the same scripted UGV profile). Scored by ``experiments.loopback.score`` from the
simulator's truth (``SimUAVTruth`` at 50 Hz, collected by this process's observer session):

- the target (N's origin) inside the image in >= 99 % of the truth samples while following;
- RMSE of the true relative position against the agent's reference <= 0.5 m;
- the longest gap between two OFFBOARD setpoints, measured by the vehicle on arrival, under PX4's
  2 Hz offboard requirement; the 100 ms target is printed beside the longest pause of the whole
  machine (``PROBE``), and measured by ``copa soak``;
- all three processes exit 0 on SIGTERM (the agent first: it sends its land command);
- the three .rrd files merge into one recording (``common.telemetry.merge_recordings``) that holds
  the expected entities of each process (read back with ``rerun.chunk.RrdReader``) and passes
  ``rerun rrd verify``.

On a failure the message carries what tells timing from the agent apart: the agent's own send-side
setpoint gap and loop overruns, the vehicle's overruns and real-time re-anchors, detection times.
"""

from __future__ import annotations

import collections
import os
import re
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml

from common import telemetry as T
from common.config import with_overrides
from experiments.loopback import STAND_IN_NICE, LoopbackFlight, score
from sim.scenario import load_scenario

pytestmark = [pytest.mark.integration, pytest.mark.slow, pytest.mark.realtime, pytest.mark.timeout(300)]

SCENARIO = "scenarios/circle_demo.yaml"
FOLLOW_S = 30.0
START_TIMEOUT_S = 90.0  # interpreters' start, heartbeat, preflight, arm, takeoff, first tag, prestream
SCENARIO_MARGIN_S = 40.0  # the simulator's scenario outlives the flight by this much
MIN_VISIBILITY = 0.99
MAX_RMSE_M = 0.5
MAX_SETPOINT_GAP_MS = 100.0  # the target: reported, measured by copa demo / copa soak
PX4_OFFBOARD_GAP_MS = 500.0  # PX4 requires offboard setpoints at > 2 Hz
# A process that only sleeps SLEEP_PROBE_S in a loop, beside the flight: its longest oversleep is a
# pause of the whole machine (a virtual machine's host freezes every process for 55-70 ms every two
# minutes on this project's 2-core box, docs/results/soak), which no process on it can stream
# through; reported beside the gap.
SLEEP_PROBE_S = 0.002
PROBE = """
import sys, time
end = time.monotonic() + float(sys.argv[1]); worst = 0.0; last = time.monotonic()
while time.monotonic() < end:
    time.sleep(float(sys.argv[2])); now = time.monotonic(); worst = max(worst, now - last); last = now
print(1e3 * (worst - float(sys.argv[2])), flush=True)
"""

# what each process must have recorded: entity path -> minimum rows per second of following (about a
# third of what it logs on this machine: camera ~12 Hz, scene ~10 Hz, plans ~7 Hz, series 10-50 Hz)
EXPECTED_HZ = {
    T.UAV_IMAGE: 3.0,  # camera frames (decimated for telemetry) with the detected tags
    T.UAV_TAGS: 3.0,
    T.UAV_TARGET_PX: 3.0,
    T.UAV_SCENE_BODY: 3.0,
    T.UAV_SCENE_CAMERA: 3.0,
    T.UAV_SCENE_PLAN: 2.0,
    T.UAV_SCENE_REFERENCE: 1.0,
    T.UAV_SCENE_UGV_FORECAST: 1.0,
    f"{T.UAV_SERIES_IMAGE}/u_I_px": 10.0,
    f"{T.UAV_SERIES_ATTITUDE}/gimbal_angle_deg": 10.0,
    f"{T.UAV_SERIES_A_X}/measured": 2.0,
    f"{T.UAV_SERIES_OMEGA_Z}/forecast_1s": 2.0,
    T.UAV_SERIES_MPC_TIME: 2.0,
    f"{T.UAV_SERIES_MPC_QP}/iterations": 2.0,
    f"{T.UAV_SERIES_ESTIMATOR}/pos_std_m/x": 2.0,
    f"{T.UAV_SERIES_LINK}/ugv_motion": 2.0,
    "ugv/ugv1/estimate/v_x_m_s": 10.0,
    "ugv/ugv1/wheels/left_m_s": 10.0,
    T.SIM_IN_N_UAV: 3.0,
    T.SIM_WORLD_UAV: 3.0,
    T.SIM_WORLD_UGV: 3.0,
    f"{T.SIM_SERIES_IMAGE}/u_I_px": 10.0,
}
EXPECTED_EVENTS = (T.UAV_MODE, T.UAV_MPC_STATUS, T.UAV_LOG)  # at least one row each
EXPECTED_STATIC = (T.UAV_CAMERA, T.UAV_IMAGE_CENTRE, T.UAV_SCENE_UGV)


def _scenario_file(out: Path) -> Path:
    """SCENARIO with a duration that outlives the flight (the simulator ends with its scenario)."""
    sc = load_scenario(SCENARIO)
    sc = with_overrides(sc, "test", duration_s=max(sc.duration_s, FOLLOW_S + SCENARIO_MARGIN_S + START_TIMEOUT_S))
    p = out / "scenario.yaml"
    p.write_text(yaml.safe_dump(sc.model_dump(mode="json"), sort_keys=False))
    return p


def _rrd_rows(path: Path) -> tuple[collections.Counter, set, list, list]:
    """(temporal rows per entity, entities with static data, recordings, blueprints) of an .rrd file."""
    from rerun.chunk import RrdReader

    reader = RrdReader(str(path))
    rows: collections.Counter = collections.Counter()
    static: set = set()
    for ch in reader.stream():
        entity = ch.entity_path.lstrip("/")
        if ch.is_static:
            static.add(entity)
        else:
            rows[entity] += ch.num_rows
    return rows, static, reader.recordings(), reader.blueprints()


def _cpu_s(pid: int) -> float | None:
    """CPU seconds (user + system) a running process has used so far (Linux /proc), None if gone."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
        return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")
    except (OSError, IndexError, ValueError):
        return None


def _runqueue_wait_s(pid: int) -> float | None:
    """Seconds a process's threads have waited for a CPU while runnable (Linux schedstat), None if gone."""
    try:
        return sum(int((t / "schedstat").read_text().split()[1]) for t in Path(f"/proc/{pid}/task").iterdir()) * 1e-9
    except (OSError, IndexError, ValueError):
        return None


def _diagnosis(flight: LoopbackFlight, summary: dict, statuses: list, machine: dict) -> str:
    """What separates a loaded machine from an agent fault (for assertion messages)."""
    c = statuses[-1].counters if statuses else {}
    keep = ("setpoint_max_gap_ms", "overruns", "setpoints", "pipeline_detections", "pipeline_frames",
            "camera_dropped", "estimator_resets", "estimator_tag_gated", "estimator_too_old", "pipeline_envelope_violations",
            "pipeline_nonfinite_setpoints")
    agent = {k: c[k] for k in keep if k in c}
    vlog = flight.log("vehicle")
    done = [ln for ln in vlog.splitlines() if "sim vehicle done" in ln]
    behind = re.findall(r"fell ([0-9.]+) s behind real time", vlog)
    return (f"\nsummary: { {k: summary.get(k) for k in ('status', 'duration_s', 'rmse_m', 'visibility_rate', 'setpoint_max_gap_ms', 'loop_ms', 'mpc_step_ms', 'tag_detect_ms', 'modes')} }"
            f"\nagent counters (its send-side setpoint gap, its loop overruns): {agent}"
            f"\nvehicle: {done[-1] if done else 'no final line'}; fell behind real time {behind or 'never'}"
            f"\nmachine: {machine}"
            f"\nlogs: {flight.log_dir}")


@pytest.fixture(scope="module")
def flown(tmp_path_factory):
    out = tmp_path_factory.mktemp("uav-loopback")
    rrd_dir = out / "rrd"
    env = T.session_env()
    flight = LoopbackFlight(_scenario_file(out), "uav.yaml", "ugv.yaml", log_dir=out / "logs", rrd_dir=rrd_dir,
                            env=env)
    t0 = time.monotonic()
    followed = False
    alive_at_end = {}
    machine = {"cores": os.cpu_count(), "load_1min_start": os.getloadavg()[0]}
    try:
        flight.start()
        followed = flight.wait_phase("follow", START_TIMEOUT_S)
        machine["nice"] = {n: os.getpriority(os.PRIO_PROCESS, pid) for n, pid in flight.pids().items()}
        if followed:
            probe = subprocess.Popen([sys.executable, "-c", PROBE, str(FOLLOW_S), str(SLEEP_PROBE_S)],
                                     stdout=subprocess.PIPE, text=True)
            cpu0 = {n: _cpu_s(p.pid) for n, p in flight.procs.items()}
            wait0 = {n: _runqueue_wait_s(p.pid) for n, p in flight.procs.items()}
            t_follow = time.monotonic()
            t_end = t_follow + FOLLOW_S
            while time.monotonic() < t_end and all(flight.alive(n) for n in flight.procs):
                time.sleep(0.1)
            cpu1 = {n: _cpu_s(p.pid) for n, p in flight.procs.items()}
            wait1 = {n: _runqueue_wait_s(p.pid) for n, p in flight.procs.items()}
            span = time.monotonic() - t_follow
            try:
                probe_out, _ = probe.communicate(timeout=5.0)
                machine["freeze_ms"] = round(float(probe_out.strip() or "nan"), 1)
            except (subprocess.TimeoutExpired, ValueError):
                probe.kill()
                machine["freeze_ms"] = None
            machine["cores_used_while_following"] = {  # CPU s per wall s of each process
                n: round((cpu1[n] - cpu0[n]) / span, 2) for n in cpu0 if cpu0[n] is not None and cpu1[n] is not None}
            machine["runqueue_wait_s_per_s"] = {  # time its threads were runnable but got no CPU
                n: round((wait1[n] - wait0[n]) / span, 2) for n in wait0 if wait0[n] is not None and wait1[n] is not None}
        alive_at_end = {n: flight.alive(n) for n in flight.procs}
        machine["load_1min_end"] = os.getloadavg()[0]
    finally:
        codes = flight.stop()
    truth, estimates, statuses = flight.obs.snapshot()
    summary = score(truth, estimates)
    yield {"flight": flight, "followed": followed, "codes": codes, "alive_at_end": alive_at_end, "summary": summary,
           "statuses": statuses, "machine": machine, "rrd_dir": rrd_dir, "env": env, "out": out, "wall_s": time.monotonic() - t0,
           "diagnosis": _diagnosis(flight, summary, statuses, machine)}


def test_the_agent_follows_on_rendered_frames(flown):
    s, why = flown["summary"], flown["diagnosis"]
    assert flown["followed"], f"never reached follow (phase {flown['flight'].phase()!r})" + why
    assert all(flown["alive_at_end"].values()), f"a process died while following: {flown['alive_at_end']}" + why
    assert s["status"] == "ok", why
    assert s["duration_s"] >= FOLLOW_S - 2.0, why  # followed the whole time (not landed early)
    assert s["truth_samples"] >= 0.8 * 50.0 * FOLLOW_S, why  # the observer saw the truth at ~50 Hz
    assert s["visibility_rate"] >= MIN_VISIBILITY, why
    assert s["rmse_m"] <= MAX_RMSE_M, why
    print(f"loopback flight: {s['duration_s']:.1f} s followed, RMSE {s['rmse_m']:.3f} m, visibility "
          f"{100 * s['visibility_rate']:.2f} %, median image distance {s['median_image_distance_px']:.1f} px, "
          f"setpoint gap {s['setpoint_max_gap_ms']:.0f} ms, wall {flown['wall_s']:.0f} s" + why)


def test_the_setpoint_stream_keeps_px4_in_offboard(flown):
    """PX4 needs offboard setpoints at > 2 Hz: the stream never gaps PX4_OFFBOARD_GAP_MS. The 100 ms
    target (MAX_SETPOINT_GAP_MS) is a speed target, measured by ``copa demo`` / ``copa soak`` and
    printed here, not asserted by a timed test (on 2 shared cores it missed in 2 of 8 runs)."""
    s = flown["summary"]
    assert flown["followed"], flown["diagnosis"]
    freeze = flown["machine"].get("freeze_ms")  # a pause of the whole machine, for the reader
    assert s["setpoint_max_gap_ms"] < PX4_OFFBOARD_GAP_MS, flown["diagnosis"]
    print(f"setpoint gap {s['setpoint_max_gap_ms']:.0f} ms (target {MAX_SETPOINT_GAP_MS:.0f} ms), "
          f"machine freeze {freeze} ms")


def test_the_stand_ins_run_below_the_agent(flown):
    """As on the robots, where the agent runs above everything else (experiments.loopback)."""
    assert flown["followed"], flown["diagnosis"]
    seen = flown["machine"]["nice"]  # each process's niceness while it flew
    assert {n: v - seen["uav"] for n, v in seen.items()} == {"uav": 0, **STAND_IN_NICE}, seen


def test_all_three_exit_0_on_sigterm(flown):
    assert flown["followed"], flown["diagnosis"]
    assert flown["codes"] == {"uav": 0, "ugv": 0, "vehicle": 0}, flown["diagnosis"]
    log = flown["flight"].log("uav")
    assert "signal SIGTERM: stopping" in log and "Traceback" not in log
    assert re.search(r"flight: landing \(.*stopping", log), "the agent sent its land command on SIGTERM"


def test_the_merged_recording_holds_every_process_and_verifies(flown):
    assert flown["followed"], flown["diagnosis"]
    files = sorted(flown["rrd_dir"].glob("*.rrd"))
    assert {f.name for f in files} == {"sim.rrd", "ugv.rrd", "uav.rrd"}
    merged = T.merge_recordings(files, flown["out"] / "flight.rrd")  # rrd optimize + rrd verify
    T.verify_rrd(merged)  # and once more on its own: the file as a viewer would load it
    rows, static, recordings, blueprints = _rrd_rows(merged)
    assert [(r.application_id, r.recording_id) for r in recordings] == \
        [(T.APPLICATION_ID, flown["env"][T.ENV_RECORDING_ID])], "one recording, the session's"
    short = {e: (rows.get(e, 0), int(hz * FOLLOW_S)) for e, hz in EXPECTED_HZ.items() if rows.get(e, 0) < hz * FOLLOW_S}
    assert not short, f"entities missing or short (rows, expected at least): {short}"
    assert all(rows.get(e, 0) >= 1 for e in EXPECTED_EVENTS), {e: rows.get(e, 0) for e in EXPECTED_EVENTS}
    assert not [e for e in EXPECTED_STATIC if e not in static], static
    assert blueprints, "the layout (blueprint) travels with the recording"
    for name in ("sim", "ugv", "uav"):  # nothing lost in the merge
        alone, _, _, _ = _rrd_rows(flown["rrd_dir"] / f"{name}.rrd")
        assert all(rows[e] == n for e, n in alone.items()), name
