"""``copa sim ...``: simulator commands (argparse lives only here).

``register(sub)`` adds ``sim`` with nested subcommands; each nested command is a function
``add_X(nested_subparsers)`` listed in ``SIM_COMMANDS`` that adds its parser and sets
``func(args) -> int``. To add ``copa sim foo``: write ``add_foo`` and append it to
``SIM_COMMANDS`` (or call ``register_sim_command(add_foo)`` before the parser is built).
"""

from __future__ import annotations

import argparse
import logging
import sys
import threading
from typing import Callable

from common.config import ConfigError
from common.transport import add_cli_arguments, config_from_cli

LOG_FORMAT = "%(asctime)s %(levelname)s %(name)s: %(message)s"
SIM_UGV_LISTEN = "tcp/127.0.0.1:7446"  # default listen endpoint of `copa sim ugv` (configs/ugv.yaml connects here)

SimCommand = Callable[[argparse._SubParsersAction], None]


def register(sub) -> None:
    """Add ``sim`` and its nested subcommands to the ``copa`` subcommands."""
    p = sub.add_parser("sim", help="simulator commands", description="Simulator commands.")
    register_nested(p)


def register_nested(parser: argparse.ArgumentParser) -> argparse._SubParsersAction:
    """Add the nested ``copa sim <command>`` subparsers (``SIM_COMMANDS``) to ``parser``."""
    nested = parser.add_subparsers(dest="sim_command", metavar="SIM_COMMAND")
    for add in SIM_COMMANDS:
        add(nested)
    parser.set_defaults(func=lambda _args: (parser.print_help(), 2)[1])
    return nested


def register_sim_command(add: SimCommand) -> None:
    """Append a nested command (``add(nested_subparsers)``)."""
    if add not in SIM_COMMANDS:
        SIM_COMMANDS.append(add)


# --------------------------------------------------------------------------------------------
# copa sim ugv
# --------------------------------------------------------------------------------------------


def add_ugv(nested) -> None:
    p = nested.add_parser(
        "ugv", help="run the simulated UGV in real time, publishing its encoder ticks over Zenoh",
        description="Run the scenario's UGV in real time; publish wheel-encoder ticks on "
        "copa/<fleet>/ugv/<id>/encoders and the truth on copa/<fleet>/sim/ugv/<id>/truth.",
    )
    p.add_argument("--scenario", required=True, help="scenario YAML (e.g. scenarios/random.yaml)")
    p.add_argument("--sim-config", default="sim.yaml", help="simulator YAML (default: configs/sim.yaml)")
    p.add_argument("--vehicle", default="vehicle.yaml", help="vehicle YAML (default: configs/vehicle.yaml)")
    p.add_argument("--robot-id", default="ugv1", help="UGV id (default ugv1)")
    p.add_argument("--seed", type=int, help="override the scenario's seed")
    p.add_argument("--duration", type=float, metavar="S", help="stop after S wall-clock seconds")
    p.add_argument("--wait-subscriber", type=float, default=0.0, metavar="S",
                   help="hold simulated time at 0 until an encoder subscriber appears (at most S s)")
    p.add_argument("--log-level", default="INFO", choices=("DEBUG", "INFO", "WARNING", "ERROR"))
    add_cli_arguments(p)
    p.set_defaults(func=run_ugv)


def run_ugv(args: argparse.Namespace) -> int:
    logging.basicConfig(level=args.log_level, format=LOG_FORMAT, stream=sys.stderr)
    from common.config import load_vehicle
    from common.transport import TransportConfig, ZenohTransport
    from sim.config import load_sim_config
    from sim.scenario import load_scenario
    from sim.ugv_node import main

    try:
        scenario = load_scenario(args.scenario)
        if args.seed is not None:
            scenario = scenario.model_copy(update={"seed": args.seed})
        vehicle = load_vehicle(args.vehicle)
        sim_cfg = load_sim_config(args.sim_config)
        tcfg = config_from_cli(args, TransportConfig(listen=[SIM_UGV_LISTEN]))
    except (ConfigError, ValueError) as err:
        print(f"copa sim ugv: {err}", file=sys.stderr)
        return 2
    stop = threading.Event()
    _install_stop_handlers(stop)
    try:
        transport = ZenohTransport(tcfg)
    except Exception as err:  # noqa: BLE001 - zenoh raises ZError
        print(f"copa sim ugv: cannot open the Zenoh session: {err}", file=sys.stderr)
        return 3
    try:
        return main(scenario, vehicle, sim_cfg, transport, args.robot_id, duration_s=args.duration, stop=stop,
                    wait_subscriber_s=args.wait_subscriber)
    finally:
        transport.close()


def _install_stop_handlers(stop: threading.Event) -> None:
    import signal

    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda _s, _f: stop.set())


SIM_COMMANDS: list[SimCommand] = [add_ugv]
