"""The UGV agent node and the simulated UGV node on the in-memory transport, stepped by hand on
a fake clock (the loopback test runs the same code as processes over Zenoh)."""

import math

import numpy as np
import pytest

from common.config import load_vehicle
from common.topics import topic
from common.transport import InMemoryBus, InMemoryTransport
from sim.config import load_sim_config
from sim.scenario import load_scenario
from sim.ugv_node import SimUGVNode
from ugv_agent.config import UGVAgentConfig, load_agent_config
from ugv_agent.encoders import SimEncoderDriver
from ugv_agent.node import UGVAgent
from ugv_agent.odometry import ESTIMATOR_RMSE_BOUNDS

ROBOT = "ugv1"
PERIOD_S = 0.02


class FakeWall:
    def __init__(self):
        self.t = 1.7e9

    def __call__(self):
        return self.t


@pytest.fixture
def rig():
    wall = FakeWall()
    bus = InMemoryBus()
    sim_side, agent_side, probe = (InMemoryTransport(bus, fleet="f", wall_clock=wall) for _ in range(3))
    vehicle = load_vehicle()
    cfg = load_agent_config("ugv.yaml")
    sim = SimUGVNode(load_scenario("scenarios/random.yaml"), vehicle, load_sim_config(), sim_side, ROBOT, wall)
    agent = UGVAgent(cfg, cfg.ugv(), agent_side, SimEncoderDriver(agent_side, ROBOT), wall)
    subs = {
        "motion": probe.subscribe(topic("ugv_motion"), ROBOT, queue_size=10_000),
        "truth": probe.subscribe(topic("sim_ugv_truth"), ROBOT, queue_size=10_000),
        "status": probe.subscribe(topic("ugv_status"), ROBOT, queue_size=100),
    }
    yield wall, sim, agent, subs, sim_side
    for t in (sim_side, agent_side, probe):
        t.close()


def run(wall, sim, agent, seconds, sim_on=True):
    for _ in range(int(round(seconds / PERIOD_S))):
        if sim_on:
            sim.step()
        wall.t += PERIOD_S
        agent.step()


def test_agent_publishes_estimates_matching_truth(rig):
    wall, sim, agent, subs, _ = rig
    run(wall, sim, agent, 20.0)
    motion, truth = subs["motion"].drain(), {round(m.stamp_s, 6): m for m in subs["truth"].drain()}
    assert len(motion) == 1000
    assert [m.seq for m in motion] == list(range(1000))
    assert not motion[0].valid and motion[-1].valid
    first_valid = next(i for i, m in enumerate(motion) if m.valid)
    assert first_valid * PERIOD_S <= agent.cfg.odometry.accel_warmup_s + 2 * PERIOD_S
    valid = [m for m in motion if m.valid]
    assert all(m.v_x_valid and m.a_x_valid and m.omega_z_valid for m in valid)
    pairs = [(m, truth[round(m.stamp_s, 6)]) for m in valid]
    assert len(pairs) == len(valid)
    for name in ESTIMATOR_RMSE_BOUNDS:
        err = math.sqrt(np.mean([(getattr(m, name) - getattr(t, name)) ** 2 for m, t in pairs]))
        assert err <= ESTIMATOR_RMSE_BOUNDS[name], (name, err)


def test_estimate_goes_invalid_when_encoders_stop(rig):
    wall, sim, agent, subs, _ = rig
    run(wall, sim, agent, 2.0)
    assert subs["motion"].latest.valid
    run(wall, sim, agent, agent.cfg.stale_after_s + 3 * PERIOD_S, sim_on=False)
    last = subs["motion"].latest
    assert not last.valid and not last.v_x_valid and not last.a_x_valid and not last.omega_z_valid


def test_malformed_encoder_payloads_are_counted_in_the_status(rig):
    wall, sim, agent, subs, sim_side = rig
    key = topic("ugv_encoders").key("f", ROBOT)
    run(wall, sim, agent, 1.0)
    for bad in (b"not json", b'{"stamp_s": 1}', b"\x00" * 10):
        sim_side.put_raw(key, bad)
    run(wall, sim, agent, 2.0)
    status = subs["status"].drain()
    assert len(status) >= 2
    last = status[-1]
    assert last.counters["encoder_malformed"] == 3
    assert last.counters["published"] >= 100 and last.agent == "ugv/ugv1"
    assert subs["motion"].latest.valid  # still publishing good estimates


def test_config_file_references_the_shared_vehicle():
    cfg = load_agent_config("ugv.yaml")
    v = load_vehicle()
    assert cfg.ugv() == v.ugv
    assert cfg.vehicle_config == "vehicle.yaml"
    assert cfg.publish_rate_hz == topic("ugv_motion").rate_hz


def test_config_errors_name_the_field(tmp_path):
    from common.config import ConfigError, parse_config

    with pytest.raises(ConfigError, match="odometry.acel_cutoff_hz"):
        parse_config({"odometry": {"acel_cutoff_hz": 3}}, UGVAgentConfig)
    with pytest.raises(ConfigError, match="encoder"):
        parse_config({"encoder": {"kind": "can-bus"}}, UGVAgentConfig)
    p = tmp_path / "ugv.yaml"
    p.write_text("robot_id: r2\nvehicle_config: v.yaml\n")
    (tmp_path / "v.yaml").write_text("ugv:\n  track_width_m: 0.8\n")
    assert load_agent_config(p).ugv().track_width_m == 0.8  # relative to the agent file's folder


def test_robot_config_in_deploy_loads():
    from common.config import REPO_ROOT

    cfg = load_agent_config(REPO_ROOT / "deploy" / "ugv-robot.yaml")
    assert cfg.encoder.kind == "serial" and cfg.transport.zenoh_config_file.endswith("pair-ugv.json5")
    assert cfg.ugv() == load_vehicle().ugv
