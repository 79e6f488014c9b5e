"""``copa experiment gimbal-conditions``: its options and its run (jobs on the executor, then
``summary.json``, ``report.md`` and ``gimbal_conditions.png``)."""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from experiments.runner import TrialRun, experiment_command, workers_of

OUTPUTS = ("summary.json", "trials.csv", "report.md", "gimbal_conditions.png")
PREDICTORS = ("zoh", "tcn")
DEFAULT_SETTLE_S = 5.0


def register_gimbal_conditions(exp_sub: argparse._SubParsersAction) -> None:
    """Add ``gimbal-conditions`` to the ``copa experiment`` subcommands."""
    from common.cliargs import bounded, existing_file
    from experiments.cliopts import (add_duration_option, add_executor_options, add_out_options, add_sim_options,
                                     add_weights_option, choice_list, config_file)
    from experiments.paper import GIMBAL_CONDITIONS

    names = ",".join(GIMBAL_CONDITIONS)
    p = exp_sub.add_parser("gimbal-conditions",
                           help="the paper's real-world gimbal-compensation test in simulation: COPA under four "
                                "UGV-circle / relative-circle conditions (peak pitch, gimbal range, vertical-FOV exits)")
    p.add_argument("--conditions", type=choice_list(tuple(GIMBAL_CONDITIONS), "condition"),
                   default=list(GIMBAL_CONDITIONS), metavar="C[,C...]",
                   help=f"conditions to fly, from {names}: (a) omega_ugv 0.5, omega_rel 0.5 rad/s, r_rel 1 m; "
                        "(b) omega_rel 0.9; (c) also omega_ugv 0.8; (d) also r_rel 1.8 m (default: all four)")
    p.add_argument("--predictors", type=choice_list(PREDICTORS, "predictor"), default=["zoh"], metavar="P[,P...]",
                   help="COPA's target-motion predictor(s), each flies every condition: zoh, tcn (default: zoh)")
    p.add_argument("--scenario", type=config_file, default="scenarios/gimbal_conditions.yaml", metavar="FILE",
                   help="base scenario: its scripted UGV speed, circle height, seed, noise "
                        "(default: configs/scenarios/gimbal_conditions.yaml, 60 s at 1 m/s and 2 m)")
    add_duration_option(p, "condition")
    p.add_argument("--ugv-speed", type=bounded(float, 0.0, 10.0, lo_open=True, name="number in (0, 10]"),
                   default=None, metavar="M/S",
                   help="UGV speed on its circle (m/s, in (0, 10]; r_ugv = speed / omega_ugv; default: the base "
                        "scenario's first command, 1 m/s)")
    p.add_argument("--settle", type=bounded(float, 0.0, 3600.0, name="number in [0, 3600]"), default=DEFAULT_SETTLE_S,
                   metavar="S", help=f"peak pitch and gimbal range from this time on (s, default: {DEFAULT_SETTLE_S:g})")
    p.add_argument("--model", type=existing_file, default=None, metavar="FILE",
                   help="TCN model file (.npz or .pt checkpoint) for --predictors tcn (default: the shipped model)")
    add_out_options(p)
    add_executor_options(p)
    add_sim_options(p, predictor=False)
    add_weights_option(p, several=False)
    p.set_defaults(func=run_gimbal_conditions)


def build_jobs(args) -> list:
    from experiments.cliopts import UsageError, weights_by_method
    from experiments.gimbal_conditions.conditions import ConditionJob, condition_scenario
    from experiments.trial import load_base_scenario

    base = load_base_scenario(args.scenario, args.duration)
    if args.settle >= base.duration_s:
        raise UsageError(f"--settle {args.settle:g} s leaves nothing of the {base.duration_s:g} s run to measure")
    mpc = weights_by_method(getattr(args, "weights", None), ["copa"]).get("copa")
    model = str(args.model) if getattr(args, "model", None) is not None else None
    jobs = []
    for c in args.conditions:
        try:
            sc = condition_scenario(base, c, args.ugv_speed).model_dump()
        except ValueError as err:
            raise UsageError(f"--scenario {args.scenario}: {err}") from None
        for p in args.predictors:
            jobs.append(ConditionJob(c, p, sc, args.vehicle, args.sim_config, model, args.ugv_motion, mpc, args.settle))
    return jobs


def options(args) -> dict:
    return {"conditions": list(args.conditions), "predictors": list(args.predictors), "scenario": args.scenario,
            "duration": args.duration, "ugv_speed": args.ugv_speed, "settle": args.settle,
            "model": str(args.model) if args.model else None, "vehicle": args.vehicle, "sim_config": args.sim_config,
            "ugv_motion": args.ugv_motion,
            "weights": {w.method: str(w.path) for w in (getattr(args, "weights", None) or [])}}


@experiment_command("gimbal-conditions")
def run_gimbal_conditions(args) -> int:
    from common.config import load_vehicle
    from experiments.envelope import envelope_summary
    from experiments.gimbal_conditions.conditions import describe, job_key, run_condition_job
    from experiments.gimbal_conditions.figures import conditions_figure
    from experiments.gimbal_conditions.report import entry, report
    from experiments.paper import GIMBAL_PAPER
    from experiments.summary import provenance, write_json, write_rows_csv
    from experiments.trial import check_configs

    out: Path = args.out
    check_configs(args.vehicle, args.sim_config, args.ugv_motion)
    jobs = build_jobs(args)
    t0 = time.perf_counter()
    with TrialRun(args, "gimbal-conditions", options(args), OUTPUTS) as run:
        rows = run.run(run_condition_job, jobs, [job_key(j) for j in jobs],
                       f"gimbal-conditions ({len(args.conditions)} conditions x {len(args.predictors)} predictors)",
                       describe)
        vehicle = load_vehicle(args.vehicle)
        q, cam = vehicle.quadrotor, vehicle.camera
        first = jobs[0].scenario
        summary = {
            "conditions": [entry(r) for r in rows],
            "paper": GIMBAL_PAPER,
            "envelope": envelope_summary(rows, lambda r: r["predictor"], list(args.predictors), q.speed_max_m_s,
                                         q.accel_max_m_s2),
            "config": {"scenario": str(args.scenario), "duration_s": first["duration_s"],
                       "ugv_speed_m_s": first["ugv_motion"]["commands"][0]["speed_m_s"],
                       "height_m": first["reference"]["height_m"], "settle_s": args.settle,
                       "conditions": list(args.conditions), "predictors": list(args.predictors),
                       "model": str(args.model) if args.model else "shipped",
                       "ugv_motion": args.ugv_motion or "configs/sim.yaml", "workers": workers_of(args),
                       "scheduler": args.scheduler, "wall_s": time.perf_counter() - t0,
                       "weights": options(args)["weights"] or "configs/mpc"},
            "provenance": provenance(args),
        }
        write_json(out / "summary.json", summary)
        write_rows_csv(out / "trials.csv", rows)
        conditions_figure(rows, list(args.conditions), list(args.predictors), cam.u_max_px, cam.v_max_px,
                          out / "gimbal_conditions.png")
        (out / "report.md").write_text(report(summary))
    print((out / "report.md").read_text())
    print(f"wrote {out}/summary.json, trials.csv, trials.jsonl, report.md, gimbal_conditions.png")
    return 0
