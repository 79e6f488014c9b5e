"""``copa sim ...``: simulator commands (argparse lives only here).

``register(sub)`` adds ``sim`` with nested subcommands; each nested command is a function
``add_X(nested_subparsers)`` listed in ``SIM_COMMANDS`` that adds its parser and sets
``func(args) -> int``. To add ``copa sim foo``: write ``add_foo`` and append it to
``SIM_COMMANDS`` (or call ``register_sim_command(add_foo)`` before the parser is built).
"""

from __future__ import annotations

import argparse
import sys
from typing import Callable

from common import cliargs, telemetry
from common.node import LOG_LEVELS, ExitStatus, NodeError, configure_logging, run_node
from common.transport import add_cli_arguments, config_from_cli

SIM_UGV_LISTEN = "tls/127.0.0.1:7446"  # default listen endpoint of `copa sim ugv` (configs/ugv.yaml connects here)
SIM_IDENTITY = ("sim", "sim1")  # default identity of the simulator's nodes (certificate sim-sim1.pem)
MAX_WAIT_SUBSCRIBER_S = 3600.0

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
    parser.set_defaults(func=lambda _args: (parser.print_help(), int(ExitStatus.CONFIG_ERROR))[1])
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
        "copa/<fleet>/ugv/<id>/encoders and the truth on copa/<fleet>/sim/ugv/<id>/truth "
        "(identity sim/sim1 by default: --identity).",
    )
    p.add_argument("--scenario", type=cliargs.config_file, required=True,
                   help="scenario YAML, as given or under configs/ (e.g. scenarios/random.yaml)")
    p.add_argument("--sim-config", type=cliargs.config_file, default="sim.yaml",
                   help="simulator YAML (default: configs/sim.yaml)")
    p.add_argument("--vehicle", type=cliargs.config_file, default="vehicle.yaml",
                   help="vehicle YAML (default: configs/vehicle.yaml)")
    p.add_argument("--robot-id", type=cliargs.key_chunk, default="ugv1", help="id of the simulated UGV (default ugv1)")
    p.add_argument("--seed", type=cliargs.bounded(int, 0, 2**63 - 1, name="integer in [0, 2**63-1]"),
                   help="override the scenario's seed (integer >= 0; default: the scenario's)")
    p.add_argument("--duration", type=cliargs.positive_float, metavar="S",
                   help="stop after S wall-clock seconds (default: when the scenario ends)")
    p.add_argument("--wait-subscriber", type=cliargs.bounded(float, 0.0, MAX_WAIT_SUBSCRIBER_S,
                                                             name=f"number in [0, {MAX_WAIT_SUBSCRIBER_S:g}]"),
                   default=0.0, metavar="S",
                   help="hold simulated time at 0 until an encoder subscriber appears, at most S s "
                        "(default 0: start at once); SIGINT/SIGTERM end the wait at once")
    p.add_argument("--log-level", default="INFO", choices=LOG_LEVELS, help="log level (default: INFO)")
    add_cli_arguments(p)
    p.set_defaults(func=run_ugv)


def _load_sim_inputs(args: argparse.Namespace):
    """(scenario with the --seed override, vehicle config, simulator config) of a sim node's options."""
    from common.config import load_vehicle, with_overrides
    from sim.config import load_sim_config
    from sim.scenario import load_scenario

    scenario = load_scenario(args.scenario)
    if args.seed is not None:
        scenario = with_overrides(scenario, "--seed", seed=args.seed)
    return scenario, load_vehicle(args.vehicle), load_sim_config(args.sim_config)


def run_ugv(args: argparse.Namespace) -> int:
    configure_logging(args.log_level)

    def body(stop) -> ExitStatus:
        from common.transport import TransportConfig, open_transport
        from sim.ugv_node import main

        scenario, vehicle, sim_cfg = _load_sim_inputs(args)
        tcfg = config_from_cli(args, TransportConfig(listen=[SIM_UGV_LISTEN]))
        transport = open_transport(tcfg, identity=SIM_IDENTITY)
        try:
            return main(scenario, vehicle, sim_cfg, transport, args.robot_id, duration_s=args.duration, stop=stop,
                        wait_subscriber_s=args.wait_subscriber)
        finally:
            transport.close()

    return run_node("copa sim ugv", body)


# --------------------------------------------------------------------------------------------
# copa sim vehicle
# --------------------------------------------------------------------------------------------


def add_vehicle(nested) -> None:
    p = nested.add_parser(
        "vehicle", help="run the simulator as a PX4 vehicle over MAVLink (UDP) in real time, with the UGV over Zenoh",
        description="Run the scenario's UAV (RotorPy), gimbal and UGV in real time. The UAV speaks MAVLink 2 as PX4 "
        "SITL does toward an offboard computer (sends to --mavlink-out, answers whoever talks to it); the UGV "
        "publishes its encoder ticks and truth over Zenoh as `copa sim ugv` does. See sim/vehicle/README.md.",
    )
    p.add_argument("--scenario", type=cliargs.config_file, required=True,
                   help="scenario YAML, as given or under configs/ (e.g. scenarios/random.yaml)")
    p.add_argument("--config", type=cliargs.config_file, default="mavlink.yaml",
                   help="YAML with a sim_vehicle section (default: configs/mavlink.yaml)")
    p.add_argument("--sim-config", type=cliargs.config_file, default="sim.yaml",
                   help="simulator YAML (default: configs/sim.yaml)")
    p.add_argument("--vehicle", type=cliargs.config_file, default="vehicle.yaml",
                   help="vehicle YAML (default: configs/vehicle.yaml)")
    p.add_argument("--mavlink-out", type=cliargs.host_port, metavar="HOST:PORT",
                   help="where telemetry goes (default from the config: 127.0.0.1:14540, PX4 SITL's offboard port)")
    p.add_argument("--mavlink-listen", type=cliargs.bind_host_port, metavar="HOST:PORT",
                   help="UDP address the vehicle listens on (default from the config: 127.0.0.1:14580; port 0 = any)")
    p.add_argument("--signing-key", type=cliargs.existing_file, metavar="FILE",
                   help="MAVLink 2 signing key file (mode 0600; default: signing off)")
    p.add_argument("--start", choices=("ground", "air"), help="ground: disarmed on the ground (default); air: the "
                   "scenario's initial state, armed, in AUTO.LOITER")
    p.add_argument("--ugv-start", choices=("immediately", "offboard"),
                   help="start the UGV at once (default) or when the vehicle first enters OFFBOARD")
    p.add_argument("--no-ugv", action="store_true", help="run without the UGV and without Zenoh (default: with)")
    p.add_argument("--uav-id", type=cliargs.key_chunk, default="uav1",
                   help="id of the simulated UAV: its camera and truth topics (default uav1)")
    p.add_argument("--no-camera", action="store_true",
                   help="do not render or publish camera frames (default: 30 Hz on copa/<fleet>/uav/<id>/camera)")
    p.add_argument("--perception-config", type=cliargs.config_file, default="perception.yaml",
                   help="the camera's calibration and the bundle, as the agent reads them "
                        "(default: configs/perception.yaml)")
    p.add_argument("--robot-id", type=cliargs.key_chunk, default="ugv1", help="id of the simulated UGV (default ugv1)")
    p.add_argument("--seed", type=cliargs.bounded(int, 0, 2**63 - 1, name="integer in [0, 2**63-1]"),
                   help="override the scenario's seed (integer >= 0; default: the scenario's)")
    p.add_argument("--duration", type=cliargs.positive_float, metavar="S",
                   help="stop after S wall-clock seconds (default: when the scenario ends)")
    p.add_argument("--fault-plan", type=cliargs.existing_file, metavar="FILE", default=None,
                   help="inject the plan's vehicle-side faults (JSON written by copa demo --fault; times in s after "
                        "the first OFFBOARD entry; see sim/vehicle/faults.py); default: none")
    p.add_argument("--log-level", default="INFO", choices=LOG_LEVELS, help="log level (default: INFO)")
    add_cli_arguments(p)
    telemetry.add_cli_arguments(p)
    p.set_defaults(func=run_vehicle)


def run_vehicle(args: argparse.Namespace) -> int:
    configure_logging(args.log_level)

    def body(stop) -> ExitStatus:
        from common.config import parse_config
        from common.transport import TransportConfig, open_transport
        from sim.vehicle.config import load_vehicle_sim_config
        from sim.vehicle.node import VehicleOutputs
        from uav_agent.mavlink.errors import LinkError

        scenario, vehicle, sim_cfg = _load_sim_inputs(args)
        cfg = load_vehicle_sim_config(args.config)
        data = cfg.model_dump()
        ep = data["endpoint"]
        if args.mavlink_out:
            ep["send_to_host"], ep["send_to_port"] = args.mavlink_out
        if args.mavlink_listen:
            ep["listen_host"], ep["listen_port"] = args.mavlink_listen
        if args.signing_key:
            ep["signing_key_file"] = str(args.signing_key)
        for opt in ("start", "ugv_start"):
            if getattr(args, opt):
                data[opt] = getattr(args, opt)
        cfg = parse_config(data, type(cfg), "the command line")
        transport = None
        if not args.no_ugv:
            tcfg = config_from_cli(args, TransportConfig(listen=[SIM_UGV_LISTEN]))
            transport = open_transport(tcfg, identity=SIM_IDENTITY)
        outputs = VehicleOutputs(uav_id=args.uav_id, camera=not args.no_camera,
                                 perception_config=str(args.perception_config),
                                 telemetry=telemetry.config_from_cli(args))
        main = _import_vehicle_main()
        try:
            return main(scenario, vehicle, sim_cfg, cfg, transport, args.robot_id, duration_s=args.duration, stop=stop,
                        outputs=outputs, fault_plan=str(args.fault_plan) if args.fault_plan else None)
        except LinkError as err:  # the UDP endpoint or the signing key
            raise NodeError(str(err), ExitStatus.TRANSPORT_ERROR) from None
        finally:
            if transport is not None:
                transport.close()

    return run_node("copa sim vehicle", body)


def _import_vehicle_main():
    """``sim.vehicle.node.main``, imported without torch: rotorpy's multirotor module imports torch
    optionally (batched dynamics, unused here), which costs ~3 s of start-up and ~2.4 s of
    interpreter exit after SIGTERM on this machine. The optional import is made to fail (rotorpy
    catches the ImportError) and torch is importable again afterwards."""
    blocked = "torch" not in sys.modules
    if blocked:
        sys.modules["torch"] = None  # type: ignore[assignment]
    try:
        from sim.vehicle.node import main
    finally:
        if blocked and sys.modules.get("torch", 0) is None:
            del sys.modules["torch"]
    return main


SIM_COMMANDS: list[SimCommand] = [add_ugv, add_vehicle]
