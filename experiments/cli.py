"""The ``copa`` command line. Each package registers its own subcommands (no shared edits).

A command module exposes ``register(subparsers)``; each subcommand sets ``func(args) -> int``.
"""

from __future__ import annotations

import os

# One BLAS thread per process, set before numpy loads its BLAS: the nodes' products are small
# (the TCN's 25 x 2 window, the MPC's matrices) and OpenBLAS's worker threads spin while waiting,
# which on a loaded machine made one TCN inference 14 ms instead of 0.5 ms inside `copa uav`.
# Nodes and trials run in parallel as processes instead. (An explicit setting wins.)
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import importlib  # noqa: E402
import sys  # noqa: E402

COMMAND_MODULES = (
    "experiments.commands",
    "sim.cli",
    "ugv_agent.cli",
    "uav_agent.cli",
    "uav_agent.agent_cli",
    "common.deploy_cli",
    "uav_agent.perception.cli",
)
# modules whose ``extend(subparsers)`` adds subcommands to parsers registered above
EXTENSION_MODULES = ("experiments.predictor_cli", "experiments.commands")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="copa", description="COPA runtime, simulator and experiments")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in COMMAND_MODULES:
        try:
            mod = importlib.import_module(name)
        except ModuleNotFoundError as err:
            if err.name == name:
                continue  # package without commands yet
            raise
        mod.register(sub)
    for name in EXTENSION_MODULES:
        importlib.import_module(name).extend(sub)
    return parser


# third-party modules of the optional extras (pyproject.toml): a robot install has none of them
EXTRA_OF_MODULE = {"rotorpy": "sim", "matplotlib": "sim", "rich": "sim", "optuna": "sim", "dask": "sim",
                   "distributed": "sim", "torch": "train"}


def main(argv: list[str] | None = None) -> int:
    from common.config import ConfigError
    from experiments.cliopts import UsageError

    parser = build_parser()
    args = parser.parse_args(argv)
    args.argv = list(sys.argv[1:] if argv is None else argv)  # for the resume hint of the experiment commands
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    try:
        rc = int(args.func(args) or 0)
        if getattr(args, "stopped_by_signal", False):
            # stopped by SIGINT/SIGTERM with its trials stored and its executor shut down: skip the
            # interpreter's teardown of the simulator stack (~0.5 s, seconds on a loaded machine)
            sys.stdout.flush()
            sys.stderr.flush()
            os._exit(rc)
        return rc
    except KeyboardInterrupt:
        return 130
    except (ConfigError, UsageError) as err:  # a bad config file or override, clashing options: one line
        print(f"{parser.prog} {args.command}: {' '.join(str(err).split())}", file=sys.stderr)
        return 2
    except ModuleNotFoundError as err:
        root = (err.name or "").split(".")[0]
        if root not in EXTRA_OF_MODULE:
            raise
        extra = EXTRA_OF_MODULE[root]
        print(f"{parser.prog} {args.command}: needs the [{extra}] extra (module {root!r} is not installed): "
              f"pip install 'copa[{extra}]'", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
