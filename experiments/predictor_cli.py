"""The simulator-side ``copa predictor`` subcommands: ``record-sim`` (simulated UGV-motion logs)
and ``eval`` (E_c(h) with its figure). ``extend(subparsers)`` adds them to the ``predictor``
parser that ``uav_agent.cli`` registers (called by ``experiments.cli``)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from common.cliargs import bounded, output_dir, output_file
from uav_agent.cli import add_config_option, load_cfg

minutes = bounded(float, 0.0, 100_000.0, lo_open=True, name="number in (0, 100000]")
bootstrap_samples = bounded(int, 10, 1_000_000, name="integer in [10, 1000000]")


def extend(sub: argparse._SubParsersAction) -> None:
    """Add ``record-sim`` and ``eval`` to ``copa predictor``."""
    pred = sub.choices["predictor"]
    psub = next(a for a in pred._actions if isinstance(a, argparse._SubParsersAction))
    rec = psub.add_parser("record-sim", help="simulate UGV motion under randomized commands; write a motion log (CSV)")
    from experiments.cliopts import config_file, seed_value

    rec.add_argument("--minutes", type=minutes, default=60.0, metavar="MIN", help="simulated minutes (min, default: 60)")
    rec.add_argument("--seed", type=seed_value, default=0, help="seed of the commands and noise (integer >= 0, default: 0)")
    rec.add_argument("--out", type=output_file, required=True, metavar="FILE", help="CSV file to write (required)")
    rec.add_argument("--profile", default=None,
                     help="command profile in configs/predictor.yaml record_sim.profiles (default: record_sim.default_profile)")
    add_config_option(rec)
    rec.add_argument("--vehicle", type=config_file, default="vehicle.yaml", metavar="FILE",
                     help="vehicle config, UGV geometry and envelope (default: configs/vehicle.yaml)")
    rec.add_argument("--sim-config", type=config_file, default="sim.yaml", metavar="FILE",
                     help="simulator config, encoder noise and rates (default: configs/sim.yaml)")
    rec.set_defaults(func=_record_sim)

    ev = psub.add_parser("eval", help="E_c(h) of the TCN and ZOH on a held-out log, with block-bootstrap CIs")
    ev.add_argument("--log", type=Path, required=True, action="append", metavar="FILE",
                    help="held-out motion log (CSV); repeat to pool several logs (required; checked at the start)")
    ev.add_argument("--out", type=output_dir, required=True, metavar="DIR",
                    help="output folder, summary.json and ec.png (required)")
    ev.add_argument("--model", type=Path, default=None, metavar="FILE",
                    help="model file, .npz or .pt checkpoint (default: the shipped model; checked at the start)")
    ev.add_argument("--bootstrap", type=bootstrap_samples, default=None, metavar="N",
                    help="bootstrap resamples (count >= 10, default: configs/predictor.yaml eval.bootstrap_samples)")
    add_config_option(ev)
    ev.set_defaults(func=_eval)



def _record_sim(args) -> int:
    from uav_agent.prediction.data import write_log
    from sim.ugv_log import describe_log, simulate_log

    cfg = load_cfg(args)
    name = args.profile or cfg.record_sim.default_profile
    if name not in cfg.record_sim.profiles:
        print(f"copa predictor record-sim: --profile: unknown profile {name!r}; {args.config} record_sim.profiles has "
              f"{sorted(cfg.record_sim.profiles)}", file=sys.stderr)
        return 2
    cols = simulate_log(args.minutes, args.seed, args.profile, cfg, args.vehicle, args.sim_config)
    path = write_log(args.out, cols, formats={"left_ticks": "%d", "right_ticks": "%d"})
    print(f"wrote {path}: {describe_log(cols)} (profile {args.profile or cfg.record_sim.default_profile}, seed {args.seed})")
    return 0


def _eval(args) -> int:
    from uav_agent.prediction.data import LogFormatError
    from experiments.predictor_eval import run_eval

    for opt, path in [("--log", p) for p in args.log] + [("--model", args.model)]:
        if path is not None and not Path(path).is_file():
            print(f"copa predictor eval: {opt}: {'not a file' if Path(path).exists() else 'no such file'}: {str(path)!r}",
                  file=sys.stderr)
            return 2
    cfg = load_cfg(args)
    try:
        summary = run_eval(args.log, args.out, args.model, cfg, bootstrap=args.bootstrap, args=args)
    except LogFormatError as err:
        print(f"error: {err}")
        return 2
    red = summary["reduction_at_2s"]
    lo, hi = summary["reduction_at_2s_ci95"]
    print(f"E_c(2 s): TCN {summary['tcn'][-1]:.3f}, ZOH {summary['zoh'][-1]:.3f}; reduction {100 * red:.1f} % "
          f"(95 % CI {100 * lo:.1f} .. {100 * hi:.1f} %)")
    if summary.get("held_command"):
        ref = summary["held_command"]
        print(f"held-command reference (true state + current command, no future switches): E_c(2 s) "
              f"{ref['ec'][-1]:.3f}, reduction {100 * ref['reduction_at_2s']:.1f} %")
    print(f"wrote {args.out}/summary.json, {args.out}/ec.png")
    return 0
