"""Fixtures: a simulated vehicle (the real ``SimVehicleNode`` on a thread, real UDP on 127.0.0.1,
free ports) and the real link to it."""

from __future__ import annotations

import socket
import threading
import time
from contextlib import contextmanager

import pytest

from common.config import load_vehicle
from sim.config import load_sim_config
from sim.scenario import load_scenario
from sim.vehicle.config import VehicleSimConfig
from sim.vehicle.node import SimVehicleNode
from uav_agent.mavlink import MavlinkLinkConfig, make_link

SCENARIO = "scenarios/circle_demo.yaml"


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _merge(base: dict, upd: dict) -> dict:
    out = dict(base)
    for k, v in upd.items():
        out[k] = _merge(out.get(k, {}), v) if isinstance(v, dict) else v
    return out


@contextmanager
def sim_vehicle(transport=None, scenario: str = SCENARIO, wall_limit_s: float = 60.0, **cfg):
    """(node, port the vehicle sends to); the node runs on a thread until the block ends."""
    out = free_udp_port()
    data = _merge({"endpoint": {"listen_port": 0, "send_to_port": out}}, cfg)
    node = SimVehicleNode(load_scenario(scenario), load_vehicle(), load_sim_config(),
                          VehicleSimConfig.model_validate(data), transport)
    stop = threading.Event()
    th = threading.Thread(target=node.run, kwargs={"stop": stop, "duration_s": wall_limit_s}, daemon=True)
    th.start()
    try:
        yield node, out
    finally:
        stop.set()
        th.join(timeout=5.0)
        node.close()
        assert not th.is_alive()


@contextmanager
def link_to(port: int, **cfg):
    link = make_link(MavlinkLinkConfig(connection=f"udpin:127.0.0.1:{port}", **cfg))
    try:
        yield link
    finally:
        link.close()


def wait_until(predicate, timeout_s: float, period_s: float = 0.02):
    """predicate()'s first truthy value within timeout_s (bounded poll), else None."""
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        v = predicate()
        if v:
            return v
        time.sleep(period_s)
    return None


@pytest.fixture
def vehicle_cfg():
    return load_vehicle()


class Helpers:
    """The helpers above, for test modules (``--import-mode=importlib`` cannot import conftest)."""

    free_udp_port = staticmethod(free_udp_port)
    sim_vehicle = staticmethod(sim_vehicle)
    link_to = staticmethod(link_to)
    wait_until = staticmethod(wait_until)


@pytest.fixture
def mh():
    return Helpers
