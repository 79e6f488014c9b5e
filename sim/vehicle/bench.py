"""Benchmarks of the simulated vehicle and the link (for ``copa bench --json``; one core).

``vehicle_step_ms()``: one physics step of ``SimVehicle`` with its telemetry (PX4's onboard stream
set, ~330 frames/s) sent over UDP to 127.0.0.1, hovering in AUTO.LOITER: p50 / p99 (ms).
``setpoint_latency_ms()``: a SET_ATTITUDE_TARGET from ``MavlinkLink.send_rates_thrust`` until the
vehicle's endpoint has parsed it (same process, loopback UDP): p50 / p99 (ms).
"""

from __future__ import annotations

import socket
import time

import numpy as np

from common.config import load_vehicle
from sim.config import load_sim_config
from sim.scenario import initial_state, load_scenario
from sim.vehicle.config import VehicleSimConfig
from sim.vehicle.endpoint import MavlinkEndpoint
from sim.vehicle.vehicle import SimVehicle

SCENARIO = "scenarios/circle_demo.yaml"


def _free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _pcts(x_ms: list[float]) -> dict[str, float]:
    a = np.asarray(x_ms)
    return {"p50": float(np.percentile(a, 50)), "p99": float(np.percentile(a, 99)), "n": int(a.size)}


def vehicle_step_ms(n_steps: int = 1000) -> dict[str, float]:
    vehicle, sim_cfg = load_vehicle(), load_sim_config()
    scenario = load_scenario(SCENARIO)
    sink = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sink.bind(("127.0.0.1", 0))
    sink.setblocking(False)
    cfg = VehicleSimConfig.model_validate({"start": "air", "endpoint": {"listen_port": 0,
                                                                        "send_to_port": sink.getsockname()[1]}})
    ep = MavlinkEndpoint(cfg.endpoint)
    try:
        v = SimVehicle(vehicle, sim_cfg, cfg, initial_state(scenario, vehicle), ep)
        dt = sim_cfg.rates.physics_dt_s
        times = []
        for _ in range(n_steps):
            t0 = time.perf_counter()
            for msg, addr in ep.poll():
                v.handle(msg, addr)
            v.step(dt)
            v.send_streams()
            times.append((time.perf_counter() - t0) * 1e3)
            try:
                while sink.recv(65535):
                    pass
            except BlockingIOError:
                pass
        return _pcts(times)
    finally:
        ep.close()
        sink.close()


def setpoint_latency_ms(n: int = 300) -> dict[str, float]:
    from uav_agent.mavlink import MavlinkLinkConfig, make_link

    port = _free_udp_port()
    cfg = VehicleSimConfig.model_validate({"endpoint": {"listen_port": 0, "send_to_port": port}})
    ep = MavlinkEndpoint(cfg.endpoint)
    link = make_link(MavlinkLinkConfig(connection=f"udpin:127.0.0.1:{port}", message_rates_hz={}))
    try:
        # the vehicle's heartbeat makes the link know its address and system id
        ep.send(ep.mav.heartbeat_encode(2, 12, 1, 0, 3))
        link.wait_heartbeat(2.0)
        link.set_hover_thrust(0.4)
        out = []
        for _ in range(n):
            t0 = time.perf_counter()
            link.send_rates_thrust(9.81, np.zeros(3))
            while True:
                msgs = [m for m, _ in ep.poll() if m.get_type() == "SET_ATTITUDE_TARGET"]
                if msgs:
                    break
                if time.perf_counter() - t0 > 0.5:
                    break
            out.append((time.perf_counter() - t0) * 1e3)
        return _pcts(out)
    finally:
        link.close()
        ep.close()


if __name__ == "__main__":
    import json

    print(json.dumps({"vehicle_step_ms": vehicle_step_ms(), "setpoint_latency_ms": setpoint_latency_ms()}, indent=1))
