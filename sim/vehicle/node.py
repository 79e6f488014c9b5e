"""``copa sim vehicle``: the simulated PX4 vehicle and the UGV in real time.

``SimVehicleNode`` hosts a ``SimVehicle`` (UAV + gimbal behind MAVLink on UDP) and, given a
transport, the UGV of ``sim.ugv_node.SimUGVNode`` (its encoder ticks and truth published over Zenoh
exactly as ``copa sim ugv`` does). One ``RateLoop`` at the physics rate (``SimConfig.rates``); each
tick runs every physics step due by the monotonic clock (after a stall of more than
``MAX_CATCH_UP_S`` the schedule is re-anchored: simulated time slows, never jumps; the stamps stay on
the wall clock), with the
incoming MAVLink handled before and the telemetry that is due sent after each step. Overruns are
counted by the loop; ``stop`` (SIGINT / SIGTERM in the CLI) ends it within one period.

Camera hook: ``frame_sinks`` is a list of callables ``sink(world: WorldState) -> None``, called at
``VehicleSimConfig.frame_rate_hz`` (30 Hz) of simulated time, in the loop's thread, with the UAV
pose, the gimbal angle and the UGV's state (``sim.vehicle.vehicle.WorldState``). A renderer appends
one that draws the frame and publishes it (e.g. bulk ``uav_camera`` messages over the node's
transport, ``node.transport``). A sink that raises is logged and counted (``sink_errors``), never
fatal; a slow one shows as loop overruns.
"""

from __future__ import annotations

import logging
import math
import threading
import time
from dataclasses import dataclass
from typing import Callable

from common.config import VehicleConfig
from common.rate import RateLoop
from common.realtime import GcPacer, paced_gc
from common.transport import Transport
from sim.config import SimConfig
from sim.scenario import Scenario, initial_state
from sim.ugv_node import SimUGVNode
from sim.vehicle.config import VehicleSimConfig
from sim.vehicle.endpoint import MavlinkEndpoint
from sim.vehicle.vehicle import SimVehicle, WorldState
from uav_agent.mavlink import px4

log = logging.getLogger(__name__)

MAX_CATCH_UP_S = 0.15  # behind real time by more than this, the schedule is re-anchored: a loaded machine then
# slows simulated time instead of delivering frames and attitude ever later (the agent's estimator drops
# measurements older than 0.3 s; at 0.5 s behind, every frame of a starved run was useless to it)
DUE_EPS = 1e-3
HOUSEKEEPING_S = 1.0
FrameSink = Callable[[WorldState], None]
VEHICLE_ROLE = "sim_vehicle"  # liveliness role of the simulated vehicle (the ACL allows sim, sim_ugv, sim_vehicle)


class SimVehicleNode:
    """Real-time host of the simulated vehicle and UGV (module docstring)."""

    def __init__(self, scenario: Scenario, vehicle: VehicleConfig, sim_cfg: SimConfig, cfg: VehicleSimConfig,
                 transport: Transport | None = None, robot_id: str = "ugv1",
                 wall_clock: Callable[[], float] = time.time, clock: Callable[[], float] = time.monotonic):
        self.scenario = scenario
        self.cfg = cfg
        self.transport = transport
        self._wall, self._clock = wall_clock, clock
        self.dt = sim_cfg.rates.physics_dt_s
        self.endpoint = MavlinkEndpoint(cfg.endpoint)
        try:
            self.vehicle = SimVehicle(vehicle, sim_cfg, cfg, initial_state(scenario, vehicle), self.endpoint, wall_clock)
            self.ugv = SimUGVNode(scenario, vehicle, sim_cfg, transport, robot_id, wall_clock) if transport else None
        except Exception:
            self.endpoint.close()
            raise
        self.frame_sinks: list[FrameSink] = []
        self.tick_hooks: list[Callable[[], None]] = []  # called once per loop tick, after the physics
        self.frame_period_s = 1.0 / cfg.frame_rate_hz
        self._next_frame_s = 0.0
        self.steps = 0
        self.frames = 0
        self.reanchored = 0
        self.sink_errors = 0
        self.ugv_started = False
        self._t0: float | None = None
        self._next_housekeeping = 0.0
        self._last_sink_log = -math.inf
        self.loop: RateLoop | None = None
        self.gc: GcPacer | None = None

    # ---------------------------------------------------------------- loop
    def start(self) -> None:
        """Anchor simulated time 0 to now; the UGV's encoders publish from now on, its scenario
        commands start now (``ugv_start: immediately``) or when the vehicle first enters OFFBOARD
        (``offboard``: the UGV waits at rest until then)."""
        self._t0 = self._clock()
        self.vehicle.t0_wall_s = self._wall()
        if self.ugv is not None:
            if self.cfg.ugv_start == "offboard":
                self.ugv.hold()
            self.ugv.start_real_time()
            self.ugv_started = self.cfg.ugv_start == "immediately"

    def _start_ugv(self) -> None:
        self.ugv.release()
        self.ugv_started = True
        log.info("sim vehicle: UGV started (scenario %s)", self.scenario.name)

    def tick(self) -> bool:
        """Every physics step due by now; False once the scenario has ended."""
        if self._t0 is None:
            self.start()
        now = self._clock()
        due = math.floor((now - self._t0) / self.dt + DUE_EPS) - self.steps
        limit = max(1, int(MAX_CATCH_UP_S / self.dt))
        if due > limit:
            self._t0 += (due - 1) * self.dt
            self.vehicle.t0_wall_s += (due - 1) * self.dt  # stamps stay on the wall clock (frames, truth)
            self.reanchored += 1
            log.warning("sim vehicle fell %.2f s behind real time: re-anchored", due * self.dt)
            due = 1
        v = self.vehicle
        for _ in range(max(0, due)):
            for msg, addr in self.endpoint.poll():
                v.handle(msg, addr)
            v.step(self.dt)
            v.send_streams()
            self.steps += 1
            if v.t_s + 1e-9 >= self._next_frame_s:
                self._next_frame_s += self.frame_period_s
                self._emit_frame()
        for hook in self.tick_hooks:
            try:
                hook()
            except Exception:  # noqa: BLE001 - an output's bug must not stop the vehicle
                self.sink_errors += 1
                log.exception("sim vehicle: tick hook %r failed", hook)
        if now >= self._next_housekeeping:
            self._next_housekeeping = now + HOUSEKEEPING_S
            self.endpoint.tick()
        if self.ugv is not None:
            if not self.ugv_started and self.cfg.ugv_start == "offboard" and v.entered_offboard:
                self._start_ugv()
            if not self.ugv.tick():
                return False
        elif v.t_s >= self.scenario.duration_s - 1e-9:
            return False
        return True

    def world(self) -> WorldState:
        """The vehicle now, with the UGV at the same wall-clock instant (``SimUGVNode.state_at``:
        the UGV's plant moves in encoder periods, 20 ms, while frames are rendered between them)."""
        v = self.vehicle
        return v.world_state(self.ugv.state_at(v.t0_wall_s + v.t_s) if self.ugv is not None else None)

    def _emit_frame(self) -> None:
        if not self.frame_sinks:
            return
        world = self.world()
        self.frames += 1
        for sink in list(self.frame_sinks):
            try:
                sink(world)
            except Exception as err:  # noqa: BLE001 - a renderer bug must not stop the vehicle
                self.sink_errors += 1
                now = time.monotonic()
                if now - self._last_sink_log >= 5.0:
                    self._last_sink_log = now
                    log.error("sim vehicle: frame sink %r failed: %s (%d in total)", sink, err, self.sink_errors)

    def run(self, stop: threading.Event | None = None, duration_s: float | None = None) -> dict:
        """Real time until the scenario ends, ``duration_s`` (wall s) passes or ``stop`` is set."""
        self.start()
        self.loop = RateLoop(1.0 / self.dt, name="sim/vehicle")
        with paced_gc(self.cfg.gc) as self.gc:
            stats = self.loop.run(self.tick, stop=stop, duration_s=duration_s, after_step=self.gc.after_cycle)
        return stats.as_dict()

    def counters(self) -> dict[str, int | float]:
        out = {"steps": self.steps, "frames": self.frames, "reanchored": self.reanchored,
               "sink_errors": self.sink_errors}
        if self.ugv is not None:
            out.update({f"ugv_state_{k}": n for k, n in self.ugv.state_requests.items()})
        out.update({f"mavlink_{k}": n for k, n in self.endpoint.counters().items()})
        out.update({f"vehicle_{k}": n for k, n in self.vehicle.counters().items()})
        if self.loop is not None:
            out["overruns"] = self.loop.overruns
        if self.gc is not None:
            out.update(self.gc.counters())
        return out

    def close(self) -> None:
        self.endpoint.close()


@dataclass(frozen=True)
class VehicleOutputs:
    """The Zenoh outputs besides the UGV's (``sim.vehicle.outputs``): the camera of UAV ``uav_id``
    (``camera``: render and publish frames; ``perception_config``: the calibration and bundle
    files the agent's detector reads too), its truth at ``truth_rate_hz``, and Rerun telemetry
    (``telemetry``: a ``TelemetryConfig``, off by default)."""

    uav_id: str = "uav1"
    camera: bool = True
    perception_config: str = "perception.yaml"
    truth_rate_hz: float = 50.0
    telemetry: object | None = None


def attach_outputs(node: SimVehicleNode, vehicle: VehicleConfig, sim_cfg: SimConfig, outputs: VehicleOutputs,
                   rng) -> list:
    """Wire the camera, truth and telemetry outputs to ``node``; returns what must be closed."""
    from sim.vehicle.outputs import CameraPublisher, TruthPublisher

    closables = []
    sim_tele = None
    if outputs.telemetry is not None and outputs.telemetry.enabled:
        from common.telemetry import Telemetry
        from sim.telemetry import SimTelemetry

        core = Telemetry(outputs.telemetry, node="sim")
        closables.append(core)
        sim_tele = SimTelemetry(core)
    truth = TruthPublisher(node.transport, outputs.uav_id, vehicle, outputs.truth_rate_hz, sim_tele)
    camera = None
    if outputs.camera and node.transport is not None:
        from uav_agent.perception.setup import load_perception

        parts = load_perception(outputs.perception_config)
        camera = CameraPublisher(node.transport, outputs.uav_id, vehicle, sim_cfg, parts, rng, node._wall)
        node.frame_sinks.append(camera)

    def tick() -> None:
        if node.ugv is None:
            return
        if truth.due(node.vehicle.t_s):  # the world (the UGV stepped to now) only when it is used
            truth.publish(node.world(), node.vehicle.pop_setpoint_gap())
        if camera is not None:
            camera.flush()

    node.tick_hooks.append(tick)
    return closables


def main(scenario: Scenario, vehicle: VehicleConfig, sim_cfg: SimConfig, cfg: VehicleSimConfig,
         transport: Transport | None, robot_id: str, duration_s: float | None = None,
         stop: threading.Event | None = None, outputs: VehicleOutputs | None = None,
         fault_plan: str | None = None) -> int:
    """Run the simulated vehicle (the caller owns and closes the transport); returns 0.
    ``outputs``: the camera / truth / telemetry outputs (default: camera and truth on when there
    is a transport). ``fault_plan``: a fault plan file (``sim.vehicle.faults``; default none)."""
    if transport is not None:
        transport.declare_liveliness(VEHICLE_ROLE, robot_id)
    node = SimVehicleNode(scenario, vehicle, sim_cfg, cfg, transport, robot_id)
    closables = []
    if transport is not None:
        closables = attach_outputs(node, vehicle, sim_cfg, outputs or VehicleOutputs(), scenario.streams()["camera"])
    faults = None
    if fault_plan is not None:
        from sim.vehicle.faults import VehicleFaults

        faults = VehicleFaults(fault_plan, seed=scenario.seed).attach(node)
    ep = cfg.endpoint
    log.info("sim vehicle: MAVLink on udp %s:%d -> %s:%d (system %d%s), start %s, scenario %s (%.0f s)%s",
             node.endpoint.listen_addr[0], node.endpoint.listen_addr[1], ep.send_to_host, ep.send_to_port,
             ep.system_id, ", signed" if node.endpoint.guard else "", cfg.start, scenario.name, scenario.duration_s,
             f", UGV {robot_id} over Zenoh" if transport is not None else ", no UGV")
    try:
        stats = node.run(stop=stop, duration_s=duration_s)
    finally:
        if faults is not None:
            faults.close(node.counters())
        node.close()
        for c in closables:
            c.close()
    c = node.counters()
    log.info("sim vehicle done: t_sim %.2f s, %d steps, %d overruns, %d re-anchors, mode %s, %s; mavlink %s",
             node.vehicle.t_s, node.steps, int(stats["overruns"]), node.reanchored, node.vehicle.mode.name,
             "armed" if node.vehicle.commander.armed else "disarmed",
             ", ".join(f"{k[8:]}={v}" for k, v in c.items() if k.startswith("mavlink_") and v))
    return 0


__all__ = ["FrameSink", "SimVehicleNode", "VehicleOutputs", "WorldState", "attach_outputs", "main", "px4"]
