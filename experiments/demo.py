"""``copa demo``: the main job. The simulator, the UGV agent and the UAV agent as three separate
processes on loopback (``experiments.loopback.LoopbackFlight``: Zenoh over TLS with access control
from a fresh PKI, MAVLink over UDP), flying the scenario (default: random UGV motion, relative
circle) for ``--duration`` seconds of following; the Rerun viewer opens where a display exists,
else each process records its telemetry and the demo merges the files into one ``.rrd``; all three
are stopped cleanly (the UAV agent first: it lands) and a summary is printed (``--summary FILE``
also writes it as JSON). Exits non-zero when the flight failed.

``--fault NAME[:START_S[:DURATION_S]]`` (repeatable) injects faults into the run: START_S after the
follow phase began (default 5 s), for DURATION_S (default: the fault's own, ``copa demo --help``).
The catalogue and where each is injected: ``experiments/faults/README.md``. The demo then follows
at least until the last fault has ended plus ``FAULT_TAIL_S``, and the summary gains ``faults``
(per fault: detection time and signal, recovery, setpoint gap) and ``targets`` (the fault
matrix's targets, each met or not); a missed target makes the exit code 1.
Every run's summary has ``nonfinite_setpoints``, ``envelope_violations`` (setpoints outside the
envelope as the vehicle received them), ``rejected_messages`` and ``setpoint_max_gap_ms``.

``copa sim fly`` is the in-process closed loop (as fast as it computes).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

from common.cliargs import bounded, output_dir, output_file
from experiments.cliopts import config_file, seed_value

DEFAULT_SCENARIO = "scenarios/random.yaml"
DEFAULT_DURATION_S = 60.0
START_TIMEOUT_S = 90.0  # heartbeat, arming, takeoff, first tag, prestream, OFFBOARD (plus interpreters' start)
SCENARIO_MARGIN_S = 30.0  # the simulated UGV runs this much longer than the demo follows
FAULT_TAIL_S = 4.0  # followed after the last fault's end (recovery needs 3 s)
demo_duration = bounded(float, 1.0, 86400.0, name="number in [1, 86400]")


def fault_spec(text: str):
    """``NAME[:START_S[:DURATION_S]]`` of the fault matrix (``uav_agent.fault_injection``)."""
    from uav_agent.fault_injection import parse_fault

    try:
        return parse_fault(text)
    except ValueError as err:
        raise argparse.ArgumentTypeError(str(err)) from None


def _fault_help() -> str:
    from uav_agent.fault_injection import DEFAULT_START_S, FAULTS

    names = ", ".join(f"{k.name} ({k.default_duration_s:g} s)" for k in FAULTS.values())
    return (f"inject a fault START_S s after following began (default {DEFAULT_START_S:g}) for DURATION_S s "
            f"(default per fault); repeatable. Faults (default duration): {names}")


def add_demo_parser(sub: argparse._SubParsersAction) -> None:
    d = sub.add_parser("demo", help="the main job: simulator + UGV agent + UAV agent as three processes on loopback",
                       description=__doc__.split("\n\n")[0])
    d.add_argument("--duration", type=demo_duration, default=DEFAULT_DURATION_S, metavar="S",
                   help=f"seconds of following, after take-off and OFFBOARD (s, default {DEFAULT_DURATION_S:g})")
    d.add_argument("--scenario", type=config_file, default=DEFAULT_SCENARIO, metavar="FILE",
                   help=f"scenario YAML: UGV motion and the relative trajectory (default: configs/{DEFAULT_SCENARIO})")
    d.add_argument("--seed", type=seed_value, default=None, help="override the scenario's seed (default: its own)")
    d.add_argument("--headless", action="store_true",
                   help="no viewer even where a display exists: record to the .rrd (default: open the viewer if possible)")
    d.add_argument("--no-recording", action="store_true",
                   help="no Rerun telemetry at all (less CPU: tests, soak); default: viewer or recording")
    d.add_argument("--rrd", type=output_file, default=None, metavar="FILE",
                   help="write the merged recording of the three processes here (default: OUT/demo.rrd when no "
                        "viewer is shown)")
    d.add_argument("--summary", type=output_file, default=None, metavar="FILE",
                   help="also write the summary as JSON (default: OUT/summary.json only)")
    d.add_argument("--out", type=output_dir, default=Path("out/demo"), metavar="DIR",
                   help="folder for the logs, the recording and summary.json (default: out/demo)")
    d.add_argument("--uav-config", type=config_file, default="uav.yaml", metavar="FILE",
                   help="the UAV agent's YAML (default: configs/uav.yaml)")
    d.add_argument("--ugv-config", type=config_file, default="ugv.yaml", metavar="FILE",
                   help="the UGV agent's YAML (default: configs/ugv.yaml)")
    d.add_argument("--fault", type=fault_spec, action="append", default=[], metavar="NAME[:START_S[:DURATION_S]]",
                   help=_fault_help())
    d.set_defaults(func=run_demo)


def _display() -> bool:
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


def _scenario_file(path, duration_s: float, out: Path) -> Path:
    """The scenario with a duration long enough for the demo (its UGV stops at the scenario's end)."""
    import yaml

    from common.config import with_overrides
    from sim.scenario import load_scenario

    sc = load_scenario(path)
    if sc.duration_s < duration_s + SCENARIO_MARGIN_S:
        sc = with_overrides(sc, "--duration", duration_s=duration_s + SCENARIO_MARGIN_S)
    p = out / "scenario.yaml"
    p.write_text(yaml.safe_dump(sc.model_dump(mode="json"), sort_keys=False))
    return p


def follow_duration_s(duration_s: float, specs: list) -> float:
    """How long the demo follows: ``--duration``, or longer to see the last fault end and recover."""
    return max([duration_s] + [s.end_s + FAULT_TAIL_S for s in specs])


def run_demo(args) -> int:
    from common import telemetry
    from experiments.faults import summarize
    from experiments.faults.inject import DemoFaults, FaultFiles, prepare
    from experiments.interrupt import Interrupted, stop_on_signals
    from experiments.loopback import LoopbackFlight, score

    out: Path = args.out
    out.mkdir(parents=True, exist_ok=True)
    specs = list(args.fault or [])
    duration = follow_duration_s(args.duration, specs)
    if duration > args.duration:
        print(f"copa demo: following {duration:g} s (the last fault ends at {duration - FAULT_TAIL_S:g} s)",
              flush=True)
    scenario = _scenario_file(args.scenario, duration, out)
    files = FaultFiles(out / "faults")
    for old in files.event_logs():
        old.unlink()
    wiring = prepare(specs, files)
    if not any(s.kind.side == "vehicle" for s in specs):  # the vehicle logs its counters at exit all the same
        wiring["extra_vehicle_args"] = ["--fault-plan", str(files.plan)]
    viewer = None
    rerun_connect = rrd_dir = None
    if not args.headless and not args.no_recording and _display():
        try:
            viewer, rerun_connect = telemetry.spawn_viewer()
        except (OSError, RuntimeError) as err:
            print(f"copa demo: no viewer ({err}); recording to a file instead", file=sys.stderr)
    if rerun_connect is None and not args.no_recording:
        rrd_dir = out / "rrd"
    env = telemetry.session_env()
    flight = LoopbackFlight(scenario, args.uav_config, args.ugv_config, log_dir=out / "logs", rrd_dir=rrd_dir,
                            rerun_connect=rerun_connect, seed=args.seed, env=env, **wiring)
    injector = DemoFaults(flight, specs, files)
    summary: dict = {}
    interrupted = None
    t_run_end = None
    with stop_on_signals():
        try:
            print(f"copa demo: starting the simulator, the UGV agent and the UAV agent (logs in {flight.log_dir})",
                  flush=True)
            flight.start()
            if not flight.wait_phase("follow", START_TIMEOUT_S):
                summary["status"] = f"failed: the UAV agent did not reach 'follow' within {START_TIMEOUT_S:g} s " \
                                    f"(phase '{flight.phase() or 'none'}')"
            else:
                print(f"copa demo: following for {duration:g} s", flush=True)
                injector.start(flight.obs.last_estimate.stamp_s)
                t_end = time.monotonic() + duration
                while time.monotonic() < t_end and all(flight.alive(n) or n in injector.expected_down
                                                       for n in flight.procs):
                    time.sleep(0.1)
            t_run_end = time.time()
        except Interrupted as stop:
            interrupted = stop
        finally:
            injector.stop()
            codes = flight.stop()
    truth, estimates, statuses = flight.obs.snapshot()
    figures = score(truth, estimates)
    if "status" in summary:
        figures["status"] = summary["status"]
    summary = {**figures, "exit_codes": codes, "scenario": str(args.scenario), "seed": args.seed,
               "logs": str(flight.log_dir)}
    with flight.obs.lock:
        ugv_statuses = list(flight.obs.ugv_statuses)
    fault_figures = summarize(files.event_logs(), truth, estimates, statuses, ugv_statuses, t_run_end or time.time())
    if not specs:
        for k in ("faults", "targets", "setpoint_max_gap_outside_allowed_ms",
                  "vehicle_setpoint_max_gap_outside_allowed_ms"):
            fault_figures.pop(k)
    summary.update(fault_figures)
    if injector.errors:
        summary["fault_errors"] = injector.errors
    if statuses:
        last = statuses[-1]
        summary["uav_counters"] = {k: last.counters[k] for k in (
            "pipeline_nonfinite_setpoints", "pipeline_envelope_violations", "overruns", "setpoint_max_gap_ms",
            "estimator_resets", "estimator_tag_gated") if k in last.counters}
    bad = {n: c for n, c in codes.items() if c not in (0, None)}
    if bad and summary.get("status") == "ok":
        summary["status"] = f"failed: exit codes {bad}"
    if interrupted is not None:
        summary["status"] = f"interrupted by {interrupted.signame}"
    if rrd_dir is not None:
        files = sorted(rrd_dir.glob("*.rrd"))
        target = Path(args.rrd) if args.rrd else out / "demo.rrd"
        if files:
            try:
                telemetry.merge_recordings(files, target)
                summary["rrd"] = str(target)
            except (RuntimeError, ValueError, OSError) as err:
                summary["rrd_error"] = str(err)
    elif viewer is not None:
        summary["viewer"] = rerun_connect
    _print(summary)
    text = json.dumps(summary, indent=2, default=str)
    (out / "summary.json").write_text(text + "\n")
    if args.summary:
        Path(args.summary).write_text(text + "\n")
    if interrupted is not None:
        return interrupted.exit_code
    if specs and not all(v for k, v in summary["targets"].items() if isinstance(v, bool)):
        return 1
    return 0 if summary.get("status") == "ok" else 1


def _print(s: dict) -> None:
    def ms(d):
        return f"{d['p50']:.2f} / {d['p99']:.2f} ms" if isinstance(d, dict) else "-"

    rows = [("status", s.get("status")), ("followed", f"{s.get('duration_s', 0):.1f} s"),
            ("tracking RMSE", f"{s.get('rmse_m', float('nan')):.3f} m"),
            ("visibility", f"{100 * s.get('visibility_rate', float('nan')):.2f} %"),
            ("median image distance", f"{s.get('median_image_distance_px', float('nan')):.1f} px"),
            ("longest setpoint gap", f"{s.get('setpoint_max_gap_ms', float('nan')):.0f} ms as received, "
                                     f"{s.get('agent_setpoint_max_gap_ms', float('nan')):.0f} ms as sent"),
            ("MPC step p50 / p99", ms(s.get("mpc_step_ms"))), ("control cycle p50 / p99", ms(s.get("loop_ms"))),
            ("tag detection p50 / p99", ms(s.get("tag_detect_ms"))), ("exit codes", s.get("exit_codes")),
            ("recording", s.get("rrd") or s.get("viewer") or s.get("rrd_error", "-")),
            ("non-finite / out-of-envelope setpoints", f"{s.get('nonfinite_setpoints')} / {s.get('envelope_violations')}"),
            ("rejected inputs", (s.get("rejected_messages") or {}).get("total"))]
    for f in s.get("faults", []):
        det = f.get("detected_after_ms")
        rows.append((f"fault {f['name']} @{f['start_s']:g}s",
                     f"detected {'-' if det is None else f'{det:.0f} ms'} ({f.get('signal') or f.get('effect')}), "
                     f"{'recovered' if f.get('recovered') else 'NOT recovered'}, gap {f['setpoint_max_gap_ms']:.0f} ms"))
    if "targets" in s:
        t = s["targets"]
        rows.append(("fault targets", ", ".join(f"{k} {'ok' if v else 'MISSED'}" for k, v in t.items()
                                                if isinstance(v, bool))))
    width = max(len(k) for k, _ in rows)
    print("\n".join(f"{k:<{width}}  {v}" for k, v in rows), flush=True)
