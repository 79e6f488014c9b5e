"""``copa experiment ablation``: its options and its run (jobs on the executor, then the
summary, ``trials.csv``, ``events.csv``, the figures and ``report.md``)."""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from common.cliargs import existing_file
from experiments.ablation.jobs import build_jobs, describe, job_key, run_ablation_job
from experiments.ablation.stats import event_exceedance, paired_events, summarize
from experiments.runner import TrialRun, experiment_command, workers_of

OUTPUTS = ("summary.json", "trials.csv", "events.csv", "ablation_panels.png", "transition.png", "report.md")


def register_ablation(exp_sub: argparse._SubParsersAction) -> None:
    """Add ``ablation`` to the ``copa experiment`` subcommands."""
    from experiments.cliopts import (add_duration_option, add_executor_options, add_out_options, add_sim_options,
                                     add_weights_option, config_file, seed_value, trial_count, window_s)

    p = exp_sub.add_parser("ablation", help="COPA with ZOH vs with the TCN predictor on paired random trials (McNemar)")
    p.add_argument("--trials", type=trial_count, default=200, metavar="N",
                   help="paired randomized trials, each flown with the ZOH and with the TCN (count, default: 200)")
    p.add_argument("--seed", type=seed_value, default=0, help="experiment seed (integer >= 0, default: 0)")
    add_out_options(p)
    add_executor_options(p)
    add_duration_option(p, "trial")
    p.add_argument("--scenario", type=config_file, default="scenarios/random.yaml", metavar="FILE",
                   help="base scenario of the randomized trials (default: configs/scenarios/random.yaml, 120 s)")
    p.add_argument("--model", type=existing_file, default=None, metavar="FILE",
                   help="TCN model file (.npz or .pt checkpoint; default: the shipped model)")
    # the deployed signal chain: the TCN is trained on, and on the robot fed with, the UGV agent's odometry
    add_sim_options(p, predictor=False, ugv_motion_default="odometry")
    add_weights_option(p, several=False)
    p.add_argument("--error-window", type=window_s, default=5.0, metavar="S",
                   help="time after a command change for its maximum tracking error (s, default: 5)")
    p.add_argument("--rate-window", type=window_s, default=2.0, metavar="S",
                   help="time after a command change for the peak body rates (s, default: 2)")
    p.add_argument("--no-transition", action="store_true", help="skip the transition figure (default: drawn)")
    p.set_defaults(func=run_ablation)


def options(args) -> dict:
    return {"trials": args.trials, "seed": args.seed, "scenario": args.scenario, "duration": args.duration,
            "model": str(args.model) if args.model else None, "vehicle": args.vehicle, "sim_config": args.sim_config,
            "ugv_motion": args.ugv_motion, "error_window": args.error_window, "rate_window": args.rate_window,
            "weights": {w.method: str(w.path) for w in (getattr(args, "weights", None) or [])}}


@experiment_command("ablation")
def run_ablation(args) -> int:
    from experiments.ablation.figures import ablation_panels
    from experiments.ablation.report import report
    from experiments.ablation.transition import transition_figure
    from common.config import load_vehicle
    from experiments.envelope import envelope_summary
    from experiments.summary import provenance, write_json, write_rows_csv
    from experiments.ablation.stats import PREDICTOR_PAIR
    from experiments.trial import check_configs

    out: Path = args.out
    check_configs(args.vehicle, args.sim_config, args.ugv_motion)
    jobs = build_jobs(args)
    t0 = time.perf_counter()
    with TrialRun(args, "ablation", options(args), OUTPUTS) as run:
        rows = run.run(run_ablation_job, jobs, [job_key(j) for j in jobs], f"ablation ({args.trials} trials x ZOH/TCN)",
                       describe)
        wall = time.perf_counter() - t0
        summary = summarize(rows)
        events = paired_events(rows)
        summary["event_exceedance_rate"] = event_exceedance(events)
        summary["events"] = len(events)
        trial_wall = float(np.nanmean([r["wall_s"] for r in rows]))
        summary["config"] = {"trials": args.trials, "seed": args.seed, "scenario": str(args.scenario),
                             "duration_s": args.duration, "workers": workers_of(args),
                             "scheduler": args.scheduler, "wall_s": wall,
                             "trial_wall_s_mean": trial_wall, "model": str(args.model) if args.model else "shipped",
                             "error_window_s": args.error_window, "rate_window_s": args.rate_window,
                             "ugv_motion": args.ugv_motion or "configs/sim.yaml",
                             "weights": options(args)["weights"] or "configs/mpc"}
        q = load_vehicle(args.vehicle).quadrotor
        summary["envelope"] = envelope_summary(rows, lambda r: r["predictor"], PREDICTOR_PAIR, q.speed_max_m_s,
                                               q.accel_max_m_s2)
        summary["provenance"] = provenance(args)
        write_json(out / "summary.json", summary)
        write_rows_csv(out / "trials.csv", [{k: v for k, v in r.items() if k != "events"} for r in rows])
        write_rows_csv(out / "events.csv", events)
        figs = [ablation_panels(rows, events, out / "ablation_panels.png")]
        if not args.no_transition:
            figs.append(transition_figure(out / "transition.png", args.model, args.vehicle, args.sim_config,
                                          args.ugv_motion, jobs[0].mpc if jobs else None))
        (out / "report.md").write_text(report(summary))
    print((out / "report.md").read_text())
    print(f"wrote {out}/summary.json, trials.csv, trials.jsonl, events.csv, " + ", ".join(Path(f).name for f in figs)
          + ", report.md")
    return 0
