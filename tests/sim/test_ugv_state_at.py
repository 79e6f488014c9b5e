"""``SimUGVNode.state_at``: the simulated UGV's truth at any wall-clock instant, so a frame the
vehicle renders between two encoder readings shows the UGV where it is at the frame's stamp."""

import numpy as np
import pytest

from common.config import load_vehicle
from common.transport import InMemoryBus, InMemoryTransport
from sim.config import load_sim_config
from sim.scenario import load_scenario
from sim.ugv_node import HISTORY_S, SimUGVNode
from sim.vehicle.config import VehicleSimConfig
from sim.vehicle.node import SimVehicleNode

SCENARIO = "scenarios/random.yaml"  # speeds up to ~6 m/s: a period's staleness is decimetres


class FakeWall:
    def __init__(self):
        self.t = 1.7e9

    def __call__(self):
        return self.t


def _node(wall=None):
    wall = wall or FakeWall()
    transport = InMemoryTransport(InMemoryBus(), fleet="t", wall_clock=wall)
    node = SimUGVNode(load_scenario(SCENARIO), load_vehicle(), load_sim_config(), transport, "ugv1", wall)
    node.start_real_time()
    return node, wall, transport


def _close(a, b):
    return (np.allclose(a.p_N_in_W, b.p_N_in_W, atol=1e-6) and a.yaw_rad == pytest.approx(b.yaw_rad, abs=1e-6)
            and a.v_x == pytest.approx(b.v_x, abs=1e-6) and a.omega_z == pytest.approx(b.omega_z, abs=1e-6))


def test_a_future_instant_is_where_the_plant_gets_to():
    node, _, transport = _node()
    try:
        for _ in range(150):  # 3 s: moving
            node.step()
        t_read = node.plant.state.t_s
        assert node.plant.state.v_x != 0.0
        # on the substep grid and between grid points, up to two read periods ahead
        offsets = [0.0, 0.004, 0.01, 0.013, 0.02, 0.031]
        predicted = {dt: node.state_at(node.t0_wall_s + t_read + dt) for dt in offsets}
        assert node.plant.state.t_s == t_read  # asking does not move the plant
        for dt, st in predicted.items():
            assert st.t_s == pytest.approx(t_read + dt, abs=1e-6)
        moved = np.linalg.norm(predicted[0.031].p_N_in_W - predicted[0.0].p_N_in_W)
        assert moved > 0.01  # the UGV is not at its last reading's place
        node.step()
        node.step()  # the plant now steps through those instants; the grid points must agree exactly
        for dt in (0.0, 0.01, 0.02):
            assert _close(predicted[dt], node.state_at(node.t0_wall_s + t_read + dt))
        # between grid points: the same step as the plant's, cut short
        later = node.state_at(node.t0_wall_s + t_read + 0.013)
        assert np.linalg.norm(later.p_N_in_W - predicted[0.013].p_N_in_W) < 1e-9
        assert node.state_requests["predicted"] >= len(offsets) - 1 and node.state_requests["past"] >= 3
    finally:
        transport.close()


def test_a_past_instant_is_stepped_from_the_state_before_it():
    node, _, transport = _node()
    try:
        states = []
        for _ in range(100):
            node.step()
            states.append(node.plant.state)
        for st in states[-10:]:
            assert _close(node.state_at(node.t0_wall_s + st.t_s), st)
        # older than the history: the oldest kept state, counted
        oldest = node.state_at(node.t0_wall_s + states[-1].t_s - 2 * HISTORY_S)
        assert oldest.t_s == pytest.approx(states[-1].t_s - HISTORY_S, abs=0.011)
        assert node.state_requests["too_old"] == 1
    finally:
        transport.close()


def test_prediction_is_bounded():
    node, _, transport = _node()
    try:
        node.step()
        far = node.state_at(node.t0_wall_s + node.plant.state.t_s + 60.0)
        assert far.t_s == pytest.approx(node.plant.state.t_s + HISTORY_S)
    finally:
        transport.close()


def test_the_vehicles_world_pairs_uav_and_ugv_at_one_instant():
    wall = FakeWall()
    transport = InMemoryTransport(InMemoryBus(), fleet="t", wall_clock=wall)
    cfg = VehicleSimConfig.model_validate({"endpoint": {"listen_port": 0, "send_to_port": 9}})
    node = SimVehicleNode(load_scenario(SCENARIO), load_vehicle(), load_sim_config(), cfg, transport, "ugv1",
                          wall_clock=wall)
    try:
        node.start()
        for _ in range(100):
            node.ugv.step()
        v = node.vehicle
        v.t_s = node.ugv.plant.state.t_s + 0.015 + (node.ugv.t0_wall_s - v.t0_wall_s)  # between two readings
        world = node.world()
        ugv_at_stamp = node.ugv.state_at(world.stamp_s)
        assert world.stamp_s == pytest.approx(node.ugv.t0_wall_s + node.ugv.plant.state.t_s + 0.015)
        assert _close(world.ugv, ugv_at_stamp)
        assert np.linalg.norm(world.ugv.p_N_in_W - node.ugv.plant.state.p_N_in_W) > 0.005
    finally:
        node.close()
        transport.close()
