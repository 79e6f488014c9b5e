"""``copa uav`` (run the UAV agent) and ``copa uav land`` (ask a running agent to land)."""

from __future__ import annotations

import argparse

from common import cliargs, telemetry
from common.node import LOG_LEVELS, ExitStatus, NodeError, configure_logging, run_node
from common.transport import add_cli_arguments, config_from_cli

DEFAULT_CONFIG = "uav.yaml"


def mavlink_connection(text: str) -> str:
    """A connection string the link accepts (``uav_agent.mavlink.config``: scheme, host/port,
    loopback-only listeners)."""
    from pydantic import ValidationError

    from uav_agent.mavlink.config import MavlinkLinkConfig

    try:
        MavlinkLinkConfig(connection=text)
    except ValidationError as err:
        raise argparse.ArgumentTypeError(err.errors()[0]["msg"].removeprefix("Value error, ")) from None
    return text


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("uav", help="run the UAV agent (camera + tags -> estimator -> TCN -> MPC -> PX4 over MAVLink)",
                       description="Run the UAV agent: the AprilTag bundle, the relative-state estimator, the "
                                   "target-motion predictor and the MPC, flying a PX4 autopilot over MAVLink; UGV "
                                   "motion and the agent's outputs over Zenoh (TLS + access control).")
    p.add_argument("--config", type=cliargs.config_file, default=DEFAULT_CONFIG,
                   help="agent YAML, as given or under configs/ (default: configs/uav.yaml)")
    p.add_argument("--robot-id", type=cliargs.key_chunk, help="override robot_id (default: the config's)")
    p.add_argument("--no-arm", action="store_true", default=False,
                   help="never arm or switch modes: fly only once a person has armed and switched to OFFBOARD "
                        "(default: the agent arms, takes off and requests OFFBOARD)")
    p.add_argument("--mavlink", type=mavlink_connection, metavar="CONNECTION",
                   help="override link.connection, e.g. udpin:127.0.0.1:14540 or serial:/dev/ttyTHS1:921600 "
                        "(default: the config's)")
    p.add_argument("--duration", type=cliargs.positive_float, metavar="S",
                   help="stop after S seconds (default: run until the flight ends, SIGINT or SIGTERM)")
    p.add_argument("--log-level", default="INFO", choices=LOG_LEVELS, help="log level (default: INFO)")
    p.add_argument("--inject-faults", type=cliargs.existing_file, metavar="FILE", default=None,
                   help="DEVELOPMENT ONLY: a fault plan (JSON, uav_agent/fault_injection.py) whose mpc-nan and "
                        "uav-loop-stall faults this agent injects into itself; refused unless COPA_SIMULATION=1 "
                        "and the MAVLink link is UDP on loopback (default: none)")
    add_cli_arguments(p)
    telemetry.add_cli_arguments(p)
    p.set_defaults(func=run)
    nested = p.add_subparsers(dest="uav_command", metavar="UAV_COMMAND")
    land = nested.add_parser("land", help="ask the running UAV agent to land (a command over Zenoh)",
                             description="Publish a land command to the UAV agent (needs the UAV's certificate: "
                                         "only its own identity may command it).")
    land.add_argument("--reason", default="", metavar="TEXT", type=cliargs.bounded_text(256),
                      help="text for the agent's log (at most 256 characters; default: none)")
    land.add_argument("--wait", type=cliargs.bounded(float, 0.0, 60.0, name="number in [0, 60]"), default=3.0,
                      metavar="S", help="wait this long for the agent to be reachable (s, default 3)")
    land.set_defaults(func=run_land)


def _load(args):
    from common.config import with_overrides
    from uav_agent.config import load_agent_config

    cfg = load_agent_config(args.config)
    fields = {"transport": config_from_cli(args, cfg.transport).model_dump()}
    if getattr(args, "rerun_connect", None) is not None or getattr(args, "rrd", None) is not None or \
            getattr(args, "rerun_spawn", None) or getattr(args, "rerun_recording_id", None) is not None or \
            getattr(args, "rerun_time_origin", None) is not None:
        fields["telemetry"] = telemetry.config_from_cli(args, cfg.telemetry).model_dump()
    if getattr(args, "robot_id", None):
        fields["robot_id"] = args.robot_id
    if getattr(args, "no_arm", False):
        fields["flight"] = {**cfg.flight.model_dump(), "arm": False}
    if getattr(args, "mavlink", None):
        fields["link"] = {**cfg.link.model_dump(), "connection": args.mavlink}
    source = cfg._source_dir
    cfg = with_overrides(cfg, "command line", **fields)
    cfg._source_dir = source
    return cfg


def run(args: argparse.Namespace) -> int:
    configure_logging(args.log_level)

    def body(stop):
        from uav_agent.node import main

        faults = getattr(args, "inject_faults", None)
        return main(_load(args), duration_s=args.duration, stop=stop,
                    inject_faults=str(faults) if faults is not None else None)

    return run_node("copa uav", body)


def run_land(args: argparse.Namespace) -> int:
    configure_logging(getattr(args, "log_level", "INFO"))

    def body(stop):
        from uav_agent.node import send_land

        if not send_land(_load(args), args.reason, args.wait):
            raise NodeError(f"no UAV agent answered within {args.wait:g} s (sent anyway)", ExitStatus.FAILURE)
        print("land requested")
        return ExitStatus.OK

    return run_node("copa uav land", body)
