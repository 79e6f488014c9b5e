"""``copa predictor train | bench`` (argparse only at this edge; torch imported lazily).

Registered by ``experiments.cli`` (``register(subparsers)``); each subcommand sets ``func(args)``.
The simulator-side subcommands (``record-sim``, ``eval``: they need ``sim`` / matplotlib) are
added to the same ``predictor`` parser by ``experiments.predictor_cli``.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path


def register(sub: argparse._SubParsersAction) -> None:
    pred = sub.add_parser("predictor", help="the learned target-motion predictor: simulated logs, training, evaluation")
    psub = pred.add_subparsers(dest="predictor_command", metavar="COMMAND")

    tr = psub.add_parser("train", help="train the TCN on a motion log; writes DIR/model.pt (checkpoint), DIR/model.npz (deployment) and DIR/history.csv")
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
    add_config_option(tr)
    tr.set_defaults(func=_train)

    ex = psub.add_parser("export", help="write a checkpoint's torch-free deployment file (.npz) for the robot")
    ex.add_argument("--model", type=Path, required=True, help="training checkpoint (.pt)")
    ex.add_argument("--out", type=Path, default=None, help="deployment file to write (default: beside the checkpoint, .npz)")
    ex.set_defaults(func=_export)

    bench = psub.add_parser("bench", help="predictor_ms {p50, p99}: one window on one CPU core")
    bench.add_argument("--model", type=Path, default=None)
    bench.add_argument("-n", type=int, default=2000, help="timed inferences")
    bench.add_argument("--backend", choices=("numpy", "torch"), default=None)
    bench.set_defaults(func=_bench)
    pred.set_defaults(func=lambda a: (pred.print_help(), 2)[1])


def add_config_option(p: argparse.ArgumentParser) -> None:
    p.add_argument("--config", default="predictor.yaml", help="predictor config (default: configs/predictor.yaml)")


def load_cfg(args):
    from uav_agent.prediction.config import load_predictor_config

    return load_predictor_config(args.config)


def _train(args) -> int:
    from uav_agent.prediction.data import LogFormatError, build_dataset, read_log

    cfg = load_cfg(args)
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


def _export(args) -> int:
    from uav_agent.prediction.train import CheckpointError, export_deployment

    try:
        path = export_deployment(args.model, args.out)
    except CheckpointError as err:
        print(f"copa predictor export: {err}", file=sys.stderr)
        return 2
    print(f"wrote {path}")
    return 0


def _bench(args) -> int:
    import json

    from uav_agent.prediction.tcn import bench_predictor

    print(json.dumps({"predictor_ms": bench_predictor(n=args.n, model_path=args.model, backend=args.backend)}))
    return 0
