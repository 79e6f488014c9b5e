"""``copa sim vehicle`` after a stall: when its loop falls more than MAX_CATCH_UP_S behind and
re-anchors its schedule, the wall-clock stamps of what it publishes (camera frames, truth:
``t0_wall_s + t_sim``) stay at real time. Before the fix they stayed behind by the stall for the
rest of the run, so every camera frame reached the UAV agent older than its estimator's history
(``estimator_too_old``) and the agent lost the target for good (seen in the loopback flight of
tests/integration/test_uav_loopback.py on a loaded machine)."""

import pytest

from common.config import load_vehicle
from sim.config import load_sim_config
from sim.scenario import load_scenario
from sim.vehicle.config import VehicleSimConfig
from sim.vehicle.node import MAX_CATCH_UP_S, SimVehicleNode


class Clock:
    def __init__(self, t: float):
        self.t = t

    def __call__(self) -> float:
        return self.t


def test_stamps_stay_at_real_time_after_a_re_anchor():
    mono, wall = Clock(100.0), Clock(1.7e9)
    cfg = VehicleSimConfig.model_validate({"endpoint": {"listen_port": 0, "send_to_port": 9}})
    node = SimVehicleNode(load_scenario("scenarios/parked.yaml"), load_vehicle(), load_sim_config(), cfg,
                          wall_clock=wall, clock=mono)
    try:
        node.start()
        for _ in range(50):  # 0.5 s in step
            mono.t += node.dt
            wall.t += node.dt
            node.tick()
        lag = node.vehicle.world_state().stamp_s - wall.t
        assert abs(lag) <= 2 * node.dt
        stall = 3.0 * MAX_CATCH_UP_S  # the process got no CPU for 1.5 s
        mono.t += stall
        wall.t += stall
        node.tick()
        assert node.reanchored == 1
        assert abs(node.vehicle.world_state().stamp_s - wall.t) <= 2 * node.dt
        assert node.vehicle.t_s == pytest.approx(0.51, abs=2 * node.dt)  # simulated time slowed, never jumped
    finally:
        node.close()
