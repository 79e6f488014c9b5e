"""``copa predictor train | bench`` (argparse only at this edge; torch imported lazily).

Registered by ``experiments.cli`` (``register(subparsers)``); each subcommand sets ``func(args)``.
The simulator-side subcommands (``record-sim``, ``eval``: they need ``sim`` / matplotlib) are
added to the same ``predictor`` parser by ``experiments.predictor_cli``.
"""

from __future__ import annotations

import argparse

from common import cliargs
from common.node import ExitStatus, run_node


def register(sub: argparse._SubParsersAction) -> None:
    pred = sub.add_parser("predictor", help="the learned target-motion predictor: simulated logs, training, evaluation")
    psub = pred.add_subparsers(dest="predictor_command", metavar="COMMAND")

    tr = psub.add_parser("train", help="train the TCN on a motion log; writes DIR/model.pt (checkpoint), DIR/model.npz (deployment) and DIR/history.csv")
    tr.add_argument("--data", type=cliargs.existing_file, required=True, action="append",
                    help="motion log (CSV, see uav_agent/prediction/README.md); repeat for several logs, each split "
                         "80/15/5 chronologically on its own")
    tr.add_argument("--init", type=cliargs.existing_file, default=None,
                    help="fine-tune from this checkpoint (its weights and standardization; e.g. the shipped model; "
                         "default: from scratch)")
    tr.add_argument("--out", type=cliargs.output_dir, required=True, help="output folder")
    tr.add_argument("--epochs", type=cliargs.positive_int, default=None, help="most epochs (default: train.epochs = 500)")
    tr.add_argument("--windows-per-epoch", type=cliargs.positive_int, default=None,
                    help="training windows drawn per epoch (default: train.windows_per_epoch; None = all)")
    tr.add_argument("--val-stride", type=cliargs.positive_int, default=None,
                    help="validate on every n-th window (default: train.val_stride)")
    tr.add_argument("--device", choices=("cpu", "cuda"), default="cpu", help="torch device (default: cpu)")
    tr.add_argument("--threads", type=cliargs.positive_int, default=None,
                    help="torch CPU threads (default: train.num_threads)")
    tr.add_argument("--seed", type=cliargs.nonneg_int, default=None, help="override train.seed (integer >= 0)")
    tr.add_argument("--no-progress", action="store_true", help="no progress bar (logs only)")
    add_config_option(tr)
    tr.set_defaults(func=_train)

    ex = psub.add_parser("export", help="write a checkpoint's torch-free deployment file (.npz) for the robot")
    ex.add_argument("--model", type=cliargs.existing_file, required=True, help="training checkpoint (.pt)")
    ex.add_argument("--out", type=cliargs.output_file, default=None,
                    help="deployment file to write (default: beside the checkpoint, .npz)")
    ex.set_defaults(func=_export)

    bench = psub.add_parser("bench", help="predictor_ms {p50, p99}: one window on one CPU core")
    bench.add_argument("--model", type=cliargs.existing_file, default=None,
                       help="deployment file or checkpoint (default: the shipped model)")
    bench.add_argument("-n", type=cliargs.positive_int, default=2000, help="timed inferences (default 2000)")
    bench.add_argument("--backend", choices=("numpy", "torch"), default=None,
                       help="inference backend (default: numpy for .npz, torch for .pt)")
    bench.set_defaults(func=_bench)
    pred.set_defaults(func=lambda a: (pred.print_help(), int(ExitStatus.CONFIG_ERROR))[1])


def add_config_option(p: argparse.ArgumentParser) -> None:
    p.add_argument("--config", type=cliargs.config_file, default="predictor.yaml",
                   help="predictor config, as given or under configs/ (default: configs/predictor.yaml)")


def load_cfg(args):
    from uav_agent.prediction.config import load_predictor_config

    return load_predictor_config(args.config)


def _train(args) -> int:
    def body(_stop) -> int:
        from common.config import with_overrides
        from uav_agent.prediction.data import LogFormatError, build_dataset, read_log
        from uav_agent.prediction.train import CheckpointError, init_standardizer, train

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
        if upd:  # validated like the file
            cfg = with_overrides(cfg, "command line", train=with_overrides(cfg.train, "command line", **upd).model_dump())
        logs = []
        for path in args.data:
            try:
                log = read_log(path, cfg.log, cfg.window)
            except LogFormatError as err:
                raise ValueError(f"--data {path}: {err}") from None
            for line, dt in log.gaps:
                print(f"note: {path}:{line}: gap of {dt:.3f} s, the log is split there")
            logs.append(log)
        try:
            std = init_standardizer(args.init) if args.init is not None else None
            dataset = build_dataset(logs, cfg, standardizer=std)
            res = train(dataset, cfg, args.out, epochs=args.epochs, device=args.device, progress=not args.no_progress,
                        init=args.init)
        except CheckpointError as err:
            raise ValueError(str(err)) from None
        t = res.checkpoint["training"]
        print(f"epochs run {t['epochs_run']} (best {t['best_epoch']}), val loss {t['val_loss']:.4f} vs ZOH "
              f"{t['zoh_val_loss']:.4f}, {t['wall_s']:.0f} s")
        return ExitStatus.OK

    return run_node("copa predictor train", body)


def _export(args) -> int:
    def body(_stop) -> int:
        from uav_agent.prediction.train import CheckpointError, export_deployment

        try:
            path = export_deployment(args.model, args.out)
        except CheckpointError as err:
            raise ValueError(str(err)) from None
        print(f"wrote {path}")
        return ExitStatus.OK

    return run_node("copa predictor export", body)


def _bench(args) -> int:
    def body(_stop) -> int:
        import json

        from uav_agent.prediction.tcn import bench_predictor

        print(json.dumps({"predictor_ms": bench_predictor(n=args.n, model_path=args.model, backend=args.backend)}))
        return ExitStatus.OK

    return run_node("copa predictor bench", body)
