"""``copa demo``, ``copa experiment compare|figure8|ablation|tune|gimbal-conditions`` and ``copa bench`` (argparse only
at this edge; every option has a validating type from ``common.cliargs`` / ``experiments.cliopts``).

The experiment commands share ``--workers``/``--scheduler`` (where trials run), ``--out`` with
``--resume``/``--force`` (finished trials are kept as they finish), ``--vehicle``, ``--sim-config``,
``--predictor``, ``--ugv-motion`` and ``--weights``.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from common.cliargs import bounded, output_dir
from experiments.cliopts import (ALL_METHODS, add_duration_option, add_executor_options, add_out_options,
                                 add_perception_option, add_sim_options, add_ugv_motion_option, add_weights_option, config_file, method_name,
                                 methods_list, seed_value, trial_count)

__all__ = ["register", "add_ugv_motion_option", "ALL_METHODS"]

BENCH_SECTIONS = ("ipopt", "predictor", "ugv_link", "tag_detect", "render", "estimator", "uav_loop")
bench_steps = bounded(int, 2000, 10_000_000, name="integer in [2000, 10000000]")
bench_samples = bounded(int, 10, 10_000_000, name="integer in [10, 10000000]")
tags_steps = bounded(int, 100, 10_000_000, name="integer in [100, 10000000]")
tags_repeats = bounded(int, 1, 20, name="integer in [1, 20]")
ipopt_steps = bounded(int, 1, 100_000, name="integer in [1, 100000]")


def _bench_sections(text: str) -> list[str]:
    names = [s.strip() for s in text.split(",") if s.strip()]
    bad = [s for s in names if s not in BENCH_SECTIONS]
    if bad:
        raise argparse.ArgumentTypeError(f"unknown section(s) {bad}; choose from {list(BENCH_SECTIONS)}")
    return names


def register(sub: argparse._SubParsersAction) -> None:
    from experiments.demo import add_demo_parser
    from experiments.soak import add_soak_parser

    add_demo_parser(sub)
    add_soak_parser(sub)

    exp = sub.add_parser("experiment", help="the paper's simulation experiments")
    exp_sub = exp.add_subparsers(dest="experiment", metavar="EXPERIMENT")
    cmp_ = exp_sub.add_parser("compare", help="randomized UGV motion, circular tracking: the methods on shared trials")
    cmp_.add_argument("--trials", type=trial_count, default=30, metavar="N",
                      help="shared randomized trials, each flown by every method (count, default: 30)")
    cmp_.add_argument("--seed", type=seed_value, default=0,
                      help="experiment seed: trial j's scenario seed derives from (seed, j) (integer >= 0, default: 0)")
    cmp_.add_argument("--methods", type=methods_list, default=ALL_METHODS.split(","), metavar="M[,M...]",
                      help=f"methods to fly (default: {ALL_METHODS})")
    cmp_.add_argument("--scenario", type=config_file, default="scenarios/random.yaml", metavar="FILE",
                      help="base scenario of the randomized trials (default: configs/scenarios/random.yaml)")
    add_duration_option(cmp_)
    add_out_options(cmp_)
    add_executor_options(cmp_)
    add_sim_options(cmp_)
    add_perception_option(cmp_)
    add_weights_option(cmp_)
    cmp_.set_defaults(func=_run_compare)

    f8 = exp_sub.add_parser("figure8", help="Standard/Eccentric Figure-8 x Small/Medium/Large x methods (the paper's table)")
    f8.add_argument("--methods", type=methods_list, default=ALL_METHODS.split(","), metavar="M[,M...]",
                    help=f"methods to fly (default: {ALL_METHODS})")
    f8.add_argument("--scenario", type=config_file, default="scenarios/figure8.yaml", metavar="FILE",
                    help="base figure-8 scenario, its UGV motion (default: configs/scenarios/figure8.yaml)")
    add_duration_option(f8)
    add_out_options(f8)
    add_executor_options(f8)
    add_sim_options(f8)
    add_perception_option(f8)
    add_weights_option(f8)
    f8.set_defaults(func=_run_figure8)

    from experiments.ablation import register_ablation
    from experiments.gimbal_conditions.command import register_gimbal_conditions
    from experiments.tuning.command import register_tune

    register_ablation(exp_sub)
    register_tune(exp_sub)
    register_gimbal_conditions(exp_sub)
    exp.set_defaults(func=lambda a: (exp.print_help(), 2)[1])

    bench = sub.add_parser("bench", help="timing benchmarks (MPC step, IPOPT reference, sim real-time factor, ...)")
    bench.add_argument("--json", action="store_true", help="print one JSON object (default: one line per figure)")
    bench.add_argument("--steps", type=bench_steps, default=3000, metavar="N",
                       help="closed-loop MPC steps to time (count >= 2000, default: 3000)")
    bench.add_argument("--ipopt-steps", type=ipopt_steps, default=200, metavar="N",
                       help="IPOPT steps to time (count, default: 200)")
    bench.add_argument("--samples", type=bench_samples, default=1000, metavar="N",
                       help="timed samples of tag_detect, render and estimator (count >= 10, default: 1000)")
    bench.add_argument("--tags-steps", type=tags_steps, default=3000, metavar="N",
                       help="controller steps of the tags closed loop behind uav_loop (count >= 100, default: 3000 = 30 s)")
    bench.add_argument("--tags-repeats", type=tags_repeats, default=3, metavar="N",
                       help="runs of that closed loop; its real-time factor is the fastest run's (count in [1, 20], default: 3)")
    bench.add_argument("--skip", type=_bench_sections, default=[], metavar="S[,S...]",
                       help=f"sections to skip, comma-separated from {','.join(BENCH_SECTIONS)} (default: none)")
    bench.add_argument("--vehicle", type=config_file, default="vehicle.yaml", metavar="FILE",
                       help="vehicle config YAML (default: configs/vehicle.yaml)")
    bench.add_argument("--sim-config", type=config_file, default="sim.yaml", metavar="FILE",
                       help="simulator config YAML (default: configs/sim.yaml)")
    bench.set_defaults(func=_run_bench)


def _run_compare(args) -> int:
    from experiments.compare import run_compare

    return run_compare(args)


def _run_figure8(args) -> int:
    from experiments.figure8 import run_figure8

    return run_figure8(args)


def _run_bench(args) -> int:
    from experiments.bench import run_bench
    from experiments.interrupt import Interrupted, stop_on_signals

    with stop_on_signals():
        try:
            return run_bench(args)
        except Interrupted as stop:
            print(f"copa bench: stopped by {stop.signame}")
            args.stopped_by_signal = True
            return stop.exit_code


def extend(sub: argparse._SubParsersAction) -> None:
    """``copa sim fly``: the in-process closed loop (added to ``copa sim``, which ``sim.cli`` registers)."""
    sim = sub.choices["sim"]
    nested = next(a for a in sim._actions if isinstance(a, argparse._SubParsersAction))
    fly = nested.add_parser("fly", help="one in-process closed-loop simulation (as fast as it runs): summary + plots",
                            description="The UAV pipeline, the plants and the sensors in one process, simulated "
                                        "time as fast as it computes (copa demo flies the same pipeline as three "
                                        "real processes).")
    fly.add_argument("--scenario", type=config_file, default="scenarios/circle_demo.yaml", metavar="FILE",
                     help="scenario YAML (default: configs/scenarios/circle_demo.yaml)")
    fly.add_argument("--method", type=method_name, default="copa", help="controller (default: copa)")
    fly.add_argument("--out", type=output_dir, default=Path("out/fly"), metavar="DIR",
                     help="output folder, overwritten (default: out/fly)")
    add_perception_option(fly)
    add_duration_option(fly, "run")
    add_sim_options(fly)
    add_weights_option(fly, several=False)
    fly.set_defaults(func=_run_fly)


def _run_fly(args) -> int:
    from experiments.fly import run_fly
    from experiments.interrupt import Interrupted, stop_on_signals

    with stop_on_signals():
        try:
            return run_fly(args)
        except Interrupted as stop:
            print(f"copa sim fly: stopped by {stop.signame}")
            return stop.exit_code
