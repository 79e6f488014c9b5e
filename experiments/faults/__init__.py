"""The fault matrix of the loopback demo (``copa demo --fault NAME[:START_S[:DURATION_S]]``).

The catalogue, the plan format and the agent-side injector live with the agent
(``uav_agent.fault_injection``: the simulator and the agent read the plan too); the vehicle-side
injections in ``sim.vehicle.faults``; here: the demo-side injections and the wiring
(``inject``), the forged publisher (``forge``), and the scoring (``score``: detection time,
recovery, setpoint gaps per fault). ``summarize`` reads a finished run's event logs and what the
observer saw and returns the summary's fault figures. See ``README.md`` beside this file.
"""

from __future__ import annotations

import re
from pathlib import Path

from experiments.faults.score import Timeline, gap_outside_allowed_ms, score_faults, targets, windows_from_events
from uav_agent.fault_injection import read_events

REJECTION_KEYS = re.compile(r"(decode_errors|stamp_errors|seq_errors|rejected|bad_crc|bad_data|unknown_sysid|"
                            r"implausible|unsigned|bad_signature|replay|frames_repeated|frames_stale|frames_frozen)$")
"""Counters of the agents' statuses that count a rejected input (message, frame or reading)."""


def rejected_messages(statuses_by_agent: dict[str, dict]) -> dict:
    """{'total', 'by_counter': {'<agent>.<counter>': n}} from each agent's last status counters."""
    by = {}
    for agent, counters in statuses_by_agent.items():
        for k, v in counters.items():
            if REJECTION_KEYS.search(k) and v:
                by[f"{agent}.{k}"] = int(v)
    return {"total": sum(by.values()), "by_counter": dict(sorted(by.items())),
            "note": "Zenoh access-control denials and failed TLS handshakes are not counted by Zenoh's API: "
                    "the forged publisher's check is that nothing of it reached the agent"}


def vehicle_counters(events: list[dict]) -> dict:
    """The simulated vehicle's final counters (logged at its exit), {} if it logged none."""
    last = [e for e in events if e.get("event") == "counters" and e.get("name") == "vehicle"]
    return dict(last[-1].get("counters", {})) if last else {}


def summarize(event_logs: list[Path], truth: list, estimates: list, statuses: list, ugv_statuses: list,
              t_run_end: float) -> dict:
    """The summary's fault figures for a finished run (module docstring; ``score`` for each)."""
    events = [e for p in event_logs for e in read_events(p)]
    tl = Timeline.from_messages(truth, estimates, statuses)
    faults = score_faults(events, tl, t_run_end)
    uav = dict(statuses[-1].counters) if statuses else {}
    ugv = dict(ugv_statuses[-1].counters) if ugv_statuses else {}
    veh = vehicle_counters(events)
    nonfinite = int(uav.get("pipeline_nonfinite_setpoints", 0))
    envelope = int(veh.get("vehicle_setpoints_out_of_envelope", 0))
    windows = windows_from_events(events)
    gap_out = gap_outside_allowed_ms(tl, windows, t_run_end)
    out = {
        "faults": faults,
        "nonfinite_setpoints": nonfinite,
        "envelope_violations": envelope,
        "sanitizer_clamps": int(uav.get("pipeline_envelope_violations", 0)),
        "vehicle_setpoints_rejected": int(veh.get("vehicle_setpoints_rejected", 0)),
        "rejected_messages": rejected_messages({"uav": uav, "ugv": ugv}),
        "setpoint_max_gap_outside_allowed_ms": gap_out,
        "vehicle_setpoint_max_gap_outside_allowed_ms": gap_outside_allowed_ms(tl, windows, t_run_end, "vehicle"),
        "agent_setpoint_max_gap_ms": 1e3 * max((g for _, g in tl.agent_gaps), default=0.0),
        "agent_setpoint_gaps_over_100ms": int(uav.get("setpoint_gaps_over_100ms", 0)),
    }
    out["targets"] = targets(faults, nonfinite + out["vehicle_setpoints_rejected"], envelope, gap_out)
    return out
