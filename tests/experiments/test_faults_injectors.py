"""The simulated vehicle's injections (sim.vehicle.faults) on stand-ins for its endpoint and
camera: fc-link-loss drops MAVLink both ways, attitude-delayed holds the attitude messages back in
order, the camera faults freeze / drop / scramble frames; and the demo's wiring of a plan into the
three processes (experiments.faults.inject.prepare)."""

from __future__ import annotations

import numpy as np

from experiments.faults.inject import FORGER_IDENTITY, FaultFiles, prepare
from sim.vehicle.faults import FaultyEndpoint, VehicleFaults, scramble_blocks
from uav_agent.fault_injection import ATTITUDE_DELAY_S, SIMULATION_ENV, load_plan, parse_fault, write_plan


class Msg:
    def __init__(self, kind, n):
        self.kind, self.n = kind, n

    def get_type(self):
        return self.kind


class Endpoint:
    def __init__(self):
        self.sent, self.incoming = [], []

    def poll(self):
        out, self.incoming = self.incoming, []
        return out

    def send(self, msg):
        self.sent.append(msg)

    listen_addr = ("127.0.0.1", 1)


class Active:
    def __init__(self):
        self.on = set()

    def active(self, name):
        return name in self.on


def test_fc_link_loss_drops_mavlink_both_ways_and_nothing_else_changes():
    real, faults, now = Endpoint(), Active(), [0.0]
    ep = FaultyEndpoint(real, faults, clock=lambda: now[0])
    real.incoming = [("hb", None)]
    ep.send(Msg("HEARTBEAT", 0))
    assert ep.poll() == [("hb", None)] and len(real.sent) == 1
    faults.on.add("fc-link-loss")
    real.incoming = [("sp", None), ("sp", None)]
    ep.send(Msg("HEARTBEAT", 1))
    ep.send(Msg("ATTITUDE", 2))
    assert ep.poll() == [] and len(real.sent) == 1
    assert (ep.dropped_in, ep.dropped_out) == (2, 2)
    faults.on.clear()
    ep.send(Msg("ATTITUDE", 3))
    assert [m.n for m in real.sent] == [0, 3] and ep.listen_addr == ("127.0.0.1", 1)


def test_attitude_delayed_holds_the_attitude_back_in_order_and_lets_the_rest_through():
    real, faults, now = Endpoint(), Active(), [0.0]
    ep = FaultyEndpoint(real, faults, clock=lambda: now[0])
    faults.on.add("attitude-delayed")
    ep.send(Msg("ATTITUDE", 1))
    ep.send(Msg("HEARTBEAT", 2))
    now[0] = 0.1
    ep.send(Msg("ATTITUDE_QUATERNION", 3))
    ep.flush()
    assert [m.n for m in real.sent] == [2]
    now[0] = ATTITUDE_DELAY_S + 0.001
    ep.flush()
    assert [m.n for m in real.sent] == [2, 1]
    faults.on.clear()
    ep.send(Msg("ATTITUDE", 4))  # the fault ended: queued behind the one still held, not before it
    assert [m.n for m in real.sent] == [2, 1]
    now[0] = 0.4
    ep.flush()
    assert [m.n for m in real.sent] == [2, 1, 3, 4]
    ep.send(Msg("ATTITUDE", 5))
    assert [m.n for m in real.sent] == [2, 1, 3, 4, 5]


def test_scrambled_frames_keep_their_pixels_but_not_their_layout():
    rng = np.random.default_rng(0)
    img = rng.integers(0, 255, (480, 640), dtype=np.uint8)
    out = scramble_blocks(img, np.random.default_rng(1))
    assert out.shape == img.shape and not np.array_equal(out, img)
    assert np.array_equal(np.sort(out.ravel()), np.sort(img.ravel()))
    colour = rng.integers(0, 255, (100, 90, 3), dtype=np.uint8)
    assert scramble_blocks(colour, np.random.default_rng(1)).shape == colour.shape


def test_the_camera_faults_freeze_drop_and_scramble_frames(tmp_path):
    plan = write_plan(tmp_path / "plan.json", [parse_fault("camera-freeze:1:1"), parse_fault("camera-drop:3:1"),
                                               parse_fault("tag-garbage:5:1")])
    now = [0.0]
    vf = VehicleFaults(plan, wall_clock=lambda: now[0])
    vf.schedule.start(0.0)
    rng = np.random.default_rng(0)

    def at(t):
        now[0] = t
        vf.schedule.update(t)
        img = rng.integers(0, 255, (64, 64), dtype=np.uint8)
        return img, vf.camera_image(img)

    img, out = at(0.5)
    assert out is img
    last = img
    frozen = [at(t)[1] for t in (1.1, 1.2, 1.3)]
    assert all(f is last for f in frozen)  # the last image taken before the freeze, again and again
    img, out = at(2.5)
    assert out is img
    assert at(3.5)[1] is None  # dropped
    img, out = at(5.5)
    assert out is not img and not np.array_equal(out, img)
    assert (vf.frames_frozen, vf.frames_dropped, vf.frames_scrambled) == (3, 1, 1)


def test_prepare_wires_each_side_and_only_what_the_plan_needs(tmp_path):
    files = FaultFiles(tmp_path / "faults")
    kw = prepare([parse_fault("camera-drop"), parse_fault("mpc-nan"), parse_fault("forged-publisher")], files)
    assert kw["extra_vehicle_args"] == ["--fault-plan", str(files.plan)]
    assert kw["extra_uav_args"] == ["--inject-faults", str(files.plan)]
    assert kw["uav_env"] == {SIMULATION_ENV: "1"} and kw["extra_identities"] == (FORGER_IDENTITY,)
    assert [s.name for s in load_plan(files.plan).specs()] == ["camera-drop", "mpc-nan", "forged-publisher"]
    bare = prepare([parse_fault("ugv-link-loss")], FaultFiles(tmp_path / "f2"))
    assert bare["extra_uav_args"] == [] and bare["uav_env"] == {} and bare["extra_identities"] == ()
