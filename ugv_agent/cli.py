"""``copa ugv --config configs/ugv.yaml``: run the UGV agent (argparse lives only here).

Every option is typed (``common.cliargs``) and every override is validated like the file
(``common.config.with_overrides``): a mistake ends in one line naming the option or field and
exit code 2 (``common.node.ExitStatus``), never a traceback.
"""

from __future__ import annotations

import argparse

from common import cliargs, telemetry
from common.node import LOG_LEVELS, configure_logging, run_node
from common.transport import add_cli_arguments, config_from_cli

DEFAULT_CONFIG = "ugv.yaml"


def register(sub) -> None:
    """Add ``ugv`` to the ``copa`` subcommands."""
    p = sub.add_parser("ugv", help="run the UGV agent (encoders -> odometry -> Zenoh)",
                       description="Run the UGV agent: wheel odometry published over Zenoh at 50 Hz "
                                   "(TLS + access control: transport.security, `copa deploy certs`).")
    p.add_argument("--config", type=cliargs.config_file, default=DEFAULT_CONFIG,
                   help="agent YAML, as given or under configs/ (default: configs/ugv.yaml)")
    p.add_argument("--robot-id", type=cliargs.key_chunk, help="override robot_id (default: the config's)")
    p.add_argument("--duration", type=cliargs.positive_float, metavar="S",
                   help="stop after S seconds (default: run until SIGINT/SIGTERM)")
    p.add_argument("--log-level", default="INFO", choices=LOG_LEVELS, help="log level (default: INFO)")
    add_cli_arguments(p)
    telemetry.add_cli_arguments(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    configure_logging(args.log_level)

    def body(stop):
        from common.config import with_overrides
        from ugv_agent.config import load_agent_config
        from ugv_agent.node import main

        cfg = load_agent_config(args.config)
        fields = {"transport": config_from_cli(args, cfg.transport).model_dump(),
                  "telemetry": telemetry.config_from_cli(args, cfg.telemetry).model_dump()}
        if args.robot_id:
            fields["robot_id"] = args.robot_id
        source_dir = cfg._source_dir
        cfg = with_overrides(cfg, "command line", **fields)
        cfg._source_dir = source_dir
        return main(cfg, duration_s=args.duration, stop=stop)

    return run_node("copa ugv", body)
