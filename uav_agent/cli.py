"""``copa predictor record-sim | train | eval`` (argparse only at this edge; torch imported lazily).

Registered by ``experiments.cli`` (``register(subparsers)``); each subcommand sets ``func(args)``.
"""

from __future__ import annotations

import argparse
from pathlib import Path


def register(sub: argparse._SubParsersAction) -> None:
    pred = sub.add_parser("predictor", help="the learned target-motion predictor: simulated logs, training, evaluation")
    psub = pred.add_subparsers(dest="predictor_command", metavar="COMMAND")

    rec = psub.add_parser("record-sim", help="simulate UGV motion under randomized commands; write a motion log (CSV)")
    rec.add_argument("--minutes", type=float, default=60.0, help="simulated minutes (default 60)")
    rec.add_argument("--seed", type=int, default=0)
    rec.add_argument("--out", type=Path, required=True, help="CSV file to write")
    rec.add_argument("--profile", default=None,
                     help="command profile in configs/predictor.yaml record_sim.profiles (default: record_sim.default_profile)")
    _add_config(rec)
    rec.add_argument("--vehicle", default="vehicle.yaml", help="vehicle config (UGV geometry and envelope)")
    rec.add_argument("--sim-config", default="sim.yaml", help="simulator config (encoder noise, rates)")
    rec.set_defaults(func=_record_sim)

    tr = psub.add_parser("train", help="train the TCN on a motion log; writes DIR/model.pt and DIR/history.csv")
    tr.add_argument("--data", type=Path, required=True, action="append",
                    help="motion log (CSV, see uav_agent/prediction/README.md); repeat for several logs, each split "
                         "80/15/5 chronologically on its own")
    tr.add_argument("--init", type=Path, default=None,
                    help="fine-tune from this checkpoint (its weights and standardization; e.g. the shipped model)")
    tr.add_argument("--out", type=Path, required=True, help="output folder")
    tr.add_argument("--epochs", type=int, default=None, help="most epochs (default: train.epochs = 500)")
    tr.add_argument("--windows-per-epoch", type=int, default=None,
                    help="training windows drawn per epoch (default: train.windows_per_epoch; None = all)")
    tr.add_argument("--val-stride", type=int, default=None, help="validate on every n-th window (default: train.val_stride)")
    tr.add_argument("--device", choices=("cpu", "cuda"), default="cpu")
    tr.add_argument("--threads", type=int, default=None, help="torch CPU threads (default: train.num_threads)")
    tr.add_argument("--seed", type=int, default=None, help="override train.seed")
    tr.add_argument("--no-progress", action="store_true", help="no progress bar (logs only)")
    _add_config(tr)
    tr.set_defaults(func=_train)

    ev = psub.add_parser("eval", help="E_c(h) of the TCN and ZOH on a held-out log, with block-bootstrap CIs")
    ev.add_argument("--log", type=Path, required=True, action="append",
                    help="held-out motion log (CSV); repeat to pool several logs")
    ev.add_argument("--out", type=Path, required=True, help="output folder (summary.json, ec.png)")
    ev.add_argument("--model", type=Path, default=None, help="checkpoint (default: the shipped model)")
    ev.add_argument("--bootstrap", type=int, default=None, help="bootstrap resamples (default: eval.bootstrap_samples)")
    _add_config(ev)
    ev.set_defaults(func=_eval)

    bench = psub.add_parser("bench", help="predictor_ms {p50, p99}: one window on one CPU core")
    bench.add_argument("--model", type=Path, default=None)
    bench.add_argument("-n", type=int, default=2000, help="timed inferences")
    bench.add_argument("--backend", choices=("numpy", "torch"), default=None)
    bench.set_defaults(func=_bench)
    pred.set_defaults(func=lambda a: (pred.print_help(), 2)[1])


def _add_config(p: argparse.ArgumentParser) -> None:
    p.add_argument("--config", default="predictor.yaml", help="predictor config (default: configs/predictor.yaml)")


def _load_cfg(args):
    from uav_agent.prediction.config import load_predictor_config

    return load_predictor_config(args.config)


def _record_sim(args) -> int:
    from uav_agent.prediction.data import write_log
    from uav_agent.prediction.simlog import describe_log, simulate_log

    cfg = _load_cfg(args)
    if args.minutes <= 0:
        raise SystemExit("--minutes must be positive")
    cols = simulate_log(args.minutes, args.seed, args.profile, cfg, args.vehicle, args.sim_config)
    path = write_log(args.out, cols, formats={"left_ticks": "%d", "right_ticks": "%d"})
    print(f"wrote {path}: {describe_log(cols)} (profile {args.profile or cfg.record_sim.default_profile}, seed {args.seed})")
    return 0


def _train(args) -> int:
    from uav_agent.prediction.data import LogFormatError, build_dataset, read_log

    cfg = _load_cfg(args)
    upd = {}
    if args.windows_per_epoch is not None:
        upd["windows_per_epoch"] = args.windows_per_epoch
    if args.val_stride is not None:
        upd["val_stride"] = args.val_stride
    if args.threads is not None:
        upd["num_threads"] = args.threads
    if args.seed is not None:
        upd["seed"] = args.seed
    if upd:
        cfg = cfg.model_copy(update={"train": cfg.train.model_copy(update=upd)})
    logs = []
    for path in args.data:
        try:
            log = read_log(path, cfg.log, cfg.window)
        except LogFormatError as err:
            print(f"error: {err}")
            return 2
        for line, dt in log.gaps:
            print(f"note: {path}:{line}: gap of {dt:.3f} s, the log is split there")
        logs.append(log)
    from uav_agent.prediction.train import CheckpointError, init_standardizer, train

    try:
        std = init_standardizer(args.init) if args.init is not None else None
        dataset = build_dataset(logs, cfg, standardizer=std)
        res = train(dataset, cfg, args.out, epochs=args.epochs, device=args.device, progress=not args.no_progress,
                    init=args.init)
    except (CheckpointError, ValueError) as err:
        print(f"error: {err}")
        return 2
    t = res.checkpoint["training"]
    print(f"epochs run {t['epochs_run']} (best {t['best_epoch']}), val loss {t['val_loss']:.4f} vs ZOH "
          f"{t['zoh_val_loss']:.4f}, {t['wall_s']:.0f} s")
    return 0


def _eval(args) -> int:
    from uav_agent.prediction.data import LogFormatError
    from uav_agent.prediction.evaluate import run_eval

    cfg = _load_cfg(args)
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


def _bench(args) -> int:
    import json

    from uav_agent.prediction.tcn import bench_predictor

    print(json.dumps({"predictor_ms": bench_predictor(n=args.n, model_path=args.model, backend=args.backend)}))
    return 0
