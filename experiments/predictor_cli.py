"""The simulator-side ``copa predictor`` subcommands: ``record-sim`` (simulated UGV-motion logs)
and ``eval`` (E_c(h) with its figure). ``extend(subparsers)`` adds them to the ``predictor``
parser that ``uav_agent.cli`` registers (called by ``experiments.cli``)."""

from __future__ import annotations

import argparse
from pathlib import Path

from uav_agent.cli import add_config_option, load_cfg


def extend(sub: argparse._SubParsersAction) -> None:
    """Add ``record-sim`` and ``eval`` to ``copa predictor``."""
    pred = sub.choices["predictor"]
    psub = next(a for a in pred._actions if isinstance(a, argparse._SubParsersAction))
    rec = psub.add_parser("record-sim", help="simulate UGV motion under randomized commands; write a motion log (CSV)")
    rec.add_argument("--minutes", type=float, default=60.0, help="simulated minutes (default 60)")
    rec.add_argument("--seed", type=int, default=0)
    rec.add_argument("--out", type=Path, required=True, help="CSV file to write")
    rec.add_argument("--profile", default=None,
                     help="command profile in configs/predictor.yaml record_sim.profiles (default: record_sim.default_profile)")
    add_config_option(rec)
    rec.add_argument("--vehicle", default="vehicle.yaml", help="vehicle config (UGV geometry and envelope)")
    rec.add_argument("--sim-config", default="sim.yaml", help="simulator config (encoder noise, rates)")
    rec.set_defaults(func=_record_sim)

    ev = psub.add_parser("eval", help="E_c(h) of the TCN and ZOH on a held-out log, with block-bootstrap CIs")
    ev.add_argument("--log", type=Path, required=True, action="append",
                    help="held-out motion log (CSV); repeat to pool several logs")
    ev.add_argument("--out", type=Path, required=True, help="output folder (summary.json, ec.png)")
    ev.add_argument("--model", type=Path, default=None, help="checkpoint (default: the shipped model)")
    ev.add_argument("--bootstrap", type=int, default=None, help="bootstrap resamples (default: eval.bootstrap_samples)")
    add_config_option(ev)
    ev.set_defaults(func=_eval)



def _record_sim(args) -> int:
    from uav_agent.prediction.data import write_log
    from sim.ugv_log import describe_log, simulate_log

    cfg = load_cfg(args)
    if args.minutes <= 0:
        raise SystemExit("--minutes must be positive")
    cols = simulate_log(args.minutes, args.seed, args.profile, cfg, args.vehicle, args.sim_config)
    path = write_log(args.out, cols, formats={"left_ticks": "%d", "right_ticks": "%d"})
    print(f"wrote {path}: {describe_log(cols)} (profile {args.profile or cfg.record_sim.default_profile}, seed {args.seed})")
    return 0


def _eval(args) -> int:
    from uav_agent.prediction.data import LogFormatError
    from experiments.predictor_eval import run_eval

    cfg = load_cfg(args)
    try:
        summary = run_eval(args.log, args.out, args.model, cfg, bootstrap=args.bootstrap)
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
