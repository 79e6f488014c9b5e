"""ugv_agent.plausibility: the encoder gate against the envelope (no false rejections over the
whole envelope with the simulator's encoder noise; forged stamps, spikes and counter resets
rejected or re-anchored), and the UGV agent on the in-memory transport under forged inputs (a
future-stamped reading, an integer of hundreds of digits, a counter reset)."""

import math

import numpy as np
import pytest

from common.config import load_vehicle
from common.topics import topic
from common.transport import InMemoryBus, InMemoryTransport
from sim.config import load_sim_config
from sim.scenario import load_scenario
from sim.ugv_node import SimUGVNode
from sim.ugv import UGVPlant, WheelEncoders
from ugv_agent.config import load_agent_config
from ugv_agent.encoders import SimEncoderDriver
from ugv_agent.node import UGVAgent
from ugv_agent.odometry import DiffDriveOdometry, EncoderReading
from ugv_agent.plausibility import EncoderGate, PlausibilityConfig

UGV = load_vehicle().ugv
T0 = 1.7e9  # wall clock of the fake runs (s)
DT = 0.02
M_PER_TICK = 2 * math.pi * UGV.wheel_radius_m / UGV.encoder_ticks_per_rev
ROBOT = "ugv1"


def straight(n, v=2.0, t0=T0, ticks0=0):
    """n readings at 50 Hz of a UGV driving straight at v m/s."""
    return [EncoderReading(t0 + k * DT, ticks0 + round(v * k * DT / M_PER_TICK),
                           ticks0 + round(v * k * DT / M_PER_TICK)) for k in range(n)]


def feed(gate, odo, readings, now_lag=0.001):
    out = []
    for r in readings:
        res = gate.check(r, r.stamp_s + now_lag)
        if res.reset:
            odo.reset()
        for rr in res.readings:
            out.append(odo.update(rr))
    return out


def simulate(seed, trial_s, command_period_s=5.0):
    """50 Hz encoder readings of the simulated UGV under random commands over the whole envelope
    (full speed and yaw rate included), with configs/sim.yaml's encoder noise."""
    rng = np.random.default_rng(seed)
    plant = UGVPlant(UGV)
    enc = WheelEncoders(UGV, load_sim_config().encoders, np.random.default_rng(seed + 1))
    out, k, every = [], 0, int(round(command_period_s / DT))
    while plant.state.t_s < trial_s - 1e-9:
        if k % every == 0:
            corner = [(1, 1), (-1, -1)][k // every] if k // every < 2 else None
            v, w = (corner[0] * UGV.speed_max_m_s, corner[1] * UGV.yaw_rate_max_rad_s) if corner else (
                rng.uniform(-UGV.speed_max_m_s, UGV.speed_max_m_s), rng.uniform(-UGV.yaw_rate_max_rad_s, UGV.yaw_rate_max_rad_s))
            plant.set_command(v, w)
        for _ in range(2):
            s = plant.step(DT / 2)
        out.append(enc.read(s, DT))
        k += 1
    return out


def test_no_false_rejections_over_the_envelope_with_the_simulators_noise():
    gate = EncoderGate(UGV)
    readings = simulate(7, trial_s=60.0)
    for r in readings:
        gate.check(EncoderReading(T0 + r.stamp_s, r.left_ticks, r.right_ticks), T0 + r.stamp_s + 0.005)
    c = gate.counters()
    assert c["accepted"] == len(readings)
    assert sum(v for k, v in c.items() if k != "accepted") == 0, c


def test_far_future_and_stale_stamps_are_rejected_and_never_become_the_reference():
    gate, odo = EncoderGate(UGV), DiffDriveOdometry(UGV)
    rs = straight(40)
    est = feed(gate, odo, rs[:20])
    forged_future = EncoderReading(T0 + 1000.0, 10**9, 10**9)
    stale = EncoderReading(T0 - 3600.0, 0, 0)
    for bad in (forged_future, stale):
        assert gate.check(bad, rs[19].stamp_s + 0.001).readings == []
    est += feed(gate, odo, rs[20:])
    assert gate.counters()["stamp_future"] == 1 and gate.counters()["stamp_stale"] == 1
    assert gate.counters()["accepted"] == 40
    assert est[-1].v_x == pytest.approx(2.0, abs=0.05) and est[-1].valid


def test_a_future_stamp_within_the_window_poisons_for_at_most_reanchor_after_readings():
    cfg = PlausibilityConfig()
    gate, odo = EncoderGate(UGV, cfg), DiffDriveOdometry(UGV)
    rs = straight(80)
    feed(gate, odo, rs[:40])
    ahead = EncoderReading(rs[39].stamp_s + 0.2, rs[39].left_ticks + 10, rs[39].right_ticks + 10)  # plausible ticks
    assert gate.check(ahead, rs[39].stamp_s + 0.001).readings  # inside the window: taken
    est = feed(gate, odo, rs[40:])
    c = gate.counters()
    assert c["stamp_not_rising"] == cfg.reanchor_after and c["stamp_reanchors"] == 1
    assert c["accepted"] == 40 + 1 + (40 - cfg.reanchor_after + 1)
    assert est[-1].v_x == pytest.approx(2.0, abs=0.05) and est[-1].valid  # real readings flow again


def test_a_counter_reset_is_reanchored_not_published_as_a_huge_speed():
    gate, odo = EncoderGate(UGV), DiffDriveOdometry(UGV)
    before = straight(60, v=3.0, ticks0=10**6)
    after = straight(60, v=3.0, t0=before[-1].stamp_s + DT, ticks0=0)  # the board reset its counts
    est = feed(gate, odo, before + after)
    c = gate.counters()
    assert c["counter_resets"] == 1 and c["accepted"] == 120
    assert max(abs(e.v_x) for e in est) < 3.5 and est[-1].v_x == pytest.approx(3.0, abs=0.05)
    assert est[-1].valid and odo.resets == 0  # the filters stayed warm
    ungated = DiffDriveOdometry(UGV)
    worst = min(ungated.update(r).v_x for r in before + after)
    assert worst < -1000.0  # what the odometry alone would have published


def test_a_single_spike_is_dropped_and_the_stream_goes_on():
    gate, odo = EncoderGate(UGV), DiffDriveOdometry(UGV)
    rs = straight(60)
    spike = EncoderReading(rs[30].stamp_s, rs[30].left_ticks + 50_000, rs[30].right_ticks)
    est = feed(gate, odo, rs[:30] + [spike] + rs[31:])
    c = gate.counters()
    assert c["implausible_speed"] == 1 and c["spikes"] == 1 and c["counter_resets"] == 0
    assert max(abs(e.v_x) for e in est) < 2.5 and max(abs(e.omega_z) for e in est) < 0.5


def test_an_implausible_acceleration_is_rejected():
    gate = EncoderGate(UGV)
    rs = straight(20, v=1.0)
    for r in rs:
        gate.check(r, r.stamp_s)
    last = rs[-1]
    jump = round(7.0 * DT / M_PER_TICK)  # 1 m/s -> 8 m/s in 20 ms: 350 m/s^2 (speed itself plausible)
    r = EncoderReading(last.stamp_s + DT, last.left_ticks + jump + round(DT / M_PER_TICK),
                       last.right_ticks + jump + round(DT / M_PER_TICK))
    assert gate.check(r, r.stamp_s).readings == []
    assert gate.counters()["implausible_accel"] == 1


# --------------------------------------------------------------------------------------------
# The agent under forged inputs (in-memory transport, fake wall clock)
# --------------------------------------------------------------------------------------------


class FakeWall:
    def __init__(self):
        self.t = T0

    def __call__(self):
        return self.t


@pytest.fixture
def rig():
    wall = FakeWall()
    bus = InMemoryBus()
    sim_side, agent_side, probe, attacker = (InMemoryTransport(bus, fleet="f", wall_clock=wall) for _ in range(4))
    cfg = load_agent_config("ugv.yaml")
    sim = SimUGVNode(load_scenario("scenarios/random.yaml"), load_vehicle(), load_sim_config(), sim_side, ROBOT, wall)
    agent = UGVAgent(cfg, cfg.ugv(), agent_side, SimEncoderDriver(agent_side, ROBOT), wall)
    motion = probe.subscribe(topic("ugv_motion"), ROBOT, queue_size=10_000)
    yield wall, sim, agent, motion, attacker
    for t in (sim_side, agent_side, probe, attacker):
        t.close()


def run(wall, sim, agent, seconds, between=None):
    for _ in range(int(round(seconds / DT))):
        sim.step()
        if between is not None:
            between()
        wall.t += DT
        agent.step()


def test_agent_rejects_forged_future_stamps_and_keeps_accepting_real_readings(rig):
    wall, sim, agent, motion, attacker = rig
    run(wall, sim, agent, 2.0)
    pub = attacker.publisher(topic("ugv_encoders"), ROBOT)
    from common.messages import WheelEncoderTicks

    def forge():
        pub.put(WheelEncoderTicks(stamp_s=wall.t + 1000.0, left_ticks=10**12, right_ticks=10**12))

    run(wall, sim, agent, 2.0, between=forge)  # one forged reading per real one
    msgs = motion.drain()[-90:]
    assert all(m.valid for m in msgs) and max(abs(m.v_x) for m in msgs) < 20.0
    c = agent.counters()
    assert c["encoder_stamp_rejected"] == 100 and c["reading_accepted"] >= 190


def test_agent_survives_an_integer_of_hundreds_of_digits(rig):
    wall, sim, agent, motion, attacker = rig
    run(wall, sim, agent, 1.0)
    key = topic("ugv_encoders").key("f", ROBOT)
    huge = b'{"stamp_s": %.3f, "left_ticks": %s, "right_ticks": 0}' % (wall.t, b"9" * 300)
    for payload in (huge, huge.replace(b'"right_ticks": 0', b'"right_ticks": -' + b"9" * 300),
                    b'{"stamp_s": 1e400, "left_ticks": 0, "right_ticks": 0}'):
        attacker.put_raw(key, payload)
    run(wall, sim, agent, 1.0)
    assert agent.counters()["encoder_malformed"] == 3
    assert motion.latest.valid and abs(motion.latest.v_x) < 20.0


def test_agent_recovers_from_a_board_counter_reset(rig):
    wall, sim, agent, motion, _ = rig
    run(wall, sim, agent, 2.0)
    enc = sim.encoders
    offset = {}
    real_read = enc.read

    def read_with_reset(state, dt):  # from now on the board counts from 0 again
        r = real_read(state, dt)
        if "base" not in offset:
            offset["base"] = (r.left_ticks, r.right_ticks)
        return type(r)(r.stamp_s, r.left_ticks - offset["base"][0], r.right_ticks - offset["base"][1])

    enc.read = read_with_reset
    run(wall, sim, agent, 2.0)
    msgs = motion.drain()
    assert agent.counters()["reading_counter_resets"] == 1
    assert max(abs(m.v_x) for m in msgs) <= UGV.speed_max_m_s * 1.2
    assert msgs[-1].valid
    assert np.isfinite([m.v_x for m in msgs]).all()
