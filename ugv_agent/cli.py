"""``copa ugv --config configs/ugv.yaml``: run the UGV agent (argparse lives only here)."""

from __future__ import annotations

import argparse
import logging
import sys

from common.config import ConfigError
from common import telemetry
from common.transport import add_cli_arguments, config_from_cli

DEFAULT_CONFIG = "ugv.yaml"
LOG_FORMAT = "%(asctime)s %(levelname)s %(name)s: %(message)s"


def register(sub) -> None:
    """Add ``ugv`` to the ``copa`` subcommands."""
    p = sub.add_parser("ugv", help="run the UGV agent (encoders -> odometry -> Zenoh)",
                       description="Run the UGV agent: wheel odometry published over Zenoh at 50 Hz.")
    p.add_argument("--config", default=DEFAULT_CONFIG, help="agent YAML (default: configs/ugv.yaml)")
    p.add_argument("--robot-id", help="override robot_id")
    p.add_argument("--duration", type=float, metavar="S", help="stop after S seconds (default: run until signalled)")
    p.add_argument("--log-level", default="INFO", choices=("DEBUG", "INFO", "WARNING", "ERROR"))
    add_cli_arguments(p)
    telemetry.add_cli_arguments(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    logging.basicConfig(level=args.log_level, format=LOG_FORMAT, stream=sys.stderr)
    from ugv_agent.config import load_agent_config
    from ugv_agent.node import ExitStatus, install_stop_handlers, main

    try:
        cfg = load_agent_config(args.config)
        cfg.transport = config_from_cli(args, cfg.transport)  # validated on assignment
        cfg.telemetry = telemetry.config_from_cli(args, cfg.telemetry)
        if args.robot_id:
            cfg.robot_id = args.robot_id
    except (ConfigError, ValueError) as err:  # pydantic's ValidationError is a ValueError
        print(f"copa ugv: {err}", file=sys.stderr)
        return int(ExitStatus.CONFIG_ERROR)
    import threading

    stop = threading.Event()
    install_stop_handlers(stop)
    return int(main(cfg, duration_s=args.duration, stop=stop))
