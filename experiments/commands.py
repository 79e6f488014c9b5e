"""``copa demo``, ``copa experiment compare|figure8`` and ``copa bench`` (argparse only at this edge)."""

from __future__ import annotations

import argparse
from pathlib import Path

from experiments.runner import default_workers

ALL_METHODS = "copa,coni,coni-poi,coni-pid"


def _methods(text: str) -> list[str]:
    from uav_agent.control.controllers import METHODS

    names = [m.strip() for m in text.split(",") if m.strip()]
    bad = [m for m in names if m not in METHODS]
    if bad:
        raise argparse.ArgumentTypeError(f"unknown method(s) {bad}; choose from {sorted(METHODS)}")
    return names


def _add_common(p: argparse.ArgumentParser) -> None:
    p.add_argument("--workers", type=int, default=default_workers(), help="parallel trial processes (default: all cores)")
    p.add_argument("--vehicle", default="vehicle.yaml", help="vehicle config (default: configs/vehicle.yaml)")
    p.add_argument("--sim-config", default="sim.yaml", help="simulator config (default: configs/sim.yaml)")
    p.add_argument("--predictor", choices=("zoh", "tcn"), default="zoh", help="target-motion predictor (paper's comparison: zoh)")
    add_ugv_motion_option(p)


def add_ugv_motion_option(p: argparse.ArgumentParser, default: str | None = None) -> None:
    p.add_argument("--ugv-motion", choices=("truth", "odometry"), default=default, dest="ugv_motion",
                   help="what the UGV-motion messages carry: truth (+ noise) or the UGV agent's odometry on the "
                        "simulated encoders" + (f" (default: {default})" if default else " (default: configs/sim.yaml)"))


def register(sub: argparse._SubParsersAction) -> None:
    demo = sub.add_parser("demo", help="a 60 s closed-loop COPA simulation: prints a summary, writes plots")
    demo.add_argument("--scenario", default="scenarios/circle_demo.yaml", help="scenario YAML")
    demo.add_argument("--method", default="copa", help="controller (default: copa)")
    demo.add_argument("--out", type=Path, default=Path("out/demo"), help="output folder")
    demo.add_argument("--duration", type=float, default=None, help="override the scenario duration (s)")
    _add_common(demo)
    demo.set_defaults(func=_run_demo)

    exp = sub.add_parser("experiment", help="the paper's simulation experiments")
    exp_sub = exp.add_subparsers(dest="experiment", metavar="EXPERIMENT")
    cmp_ = exp_sub.add_parser("compare", help="randomized UGV motion, circular tracking: the four methods on shared trials")
    cmp_.add_argument("--trials", type=int, default=30)
    cmp_.add_argument("--seed", type=int, default=0)
    cmp_.add_argument("--methods", type=_methods, default=ALL_METHODS)
    cmp_.add_argument("--scenario", default="scenarios/random.yaml", help="base scenario of the randomized trials")
    cmp_.add_argument("--duration", type=float, default=None, help="override the trial duration (s)")
    cmp_.add_argument("--out", type=Path, required=True)
    _add_common(cmp_)
    cmp_.set_defaults(func=_run_compare)

    f8 = exp_sub.add_parser("figure8", help="Standard/Eccentric Figure-8 x Small/Medium/Large x methods (the paper's table)")
    f8.add_argument("--methods", type=_methods, default=ALL_METHODS)
    f8.add_argument("--scenario", default="scenarios/figure8.yaml", help="base figure-8 scenario (UGV motion)")
    f8.add_argument("--duration", type=float, default=None, help="override the trial duration (s)")
    f8.add_argument("--out", type=Path, required=True)
    _add_common(f8)
    f8.set_defaults(func=_run_figure8)
    from experiments.ablation import register_ablation

    register_ablation(exp_sub)
    exp.set_defaults(func=lambda a: (exp.print_help(), 2)[1])

    bench = sub.add_parser("bench", help="timing benchmarks (MPC step, IPOPT reference, sim real-time factor, ...)")
    bench.add_argument("--json", action="store_true", help="print one JSON object")
    bench.add_argument("--steps", type=int, default=3000, help="closed-loop MPC steps to time (>= 2000)")
    bench.add_argument("--ipopt-steps", type=int, default=200, help="IPOPT steps to time")
    bench.add_argument("--skip", default="", help="comma-separated sections to skip (ipopt, predictor, ugv_link)")
    bench.add_argument("--vehicle", default="vehicle.yaml")
    bench.add_argument("--sim-config", default="sim.yaml")
    bench.set_defaults(func=_run_bench)


def _run_demo(args) -> int:
    from experiments.demo import run_demo

    return run_demo(args)


def _run_compare(args) -> int:
    from experiments.compare import run_compare

    return run_compare(args)


def _run_figure8(args) -> int:
    from experiments.figure8 import run_figure8

    return run_figure8(args)


def _run_bench(args) -> int:
    from experiments.bench import run_bench

    return run_bench(args)
