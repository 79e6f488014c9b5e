"""common.transport on the in-memory bus: latest sample, alive / at-rate / valid, sequence
checks, malformed payloads counted (never raised), queues, liveliness."""

import logging

import pytest

from common.messages import UGVMotionEstimate, WheelEncoderTicks
from common.topics import topic
from common.transport import (
    InMemoryBus,
    InMemoryTransport,
    SubscriptionPolicy,
    TransportConfig,
    config_from_cli,
    key_matches,
)

MOTION = topic("ugv_motion")
PERIOD = 1.0 / MOTION.rate_hz


WALL_S = 1.7e9  # the receivers' wall clock (s); stamps are checked against it


class FakeClock:
    def __init__(self, t=1000.0):
        self.t = t

    def __call__(self):
        return self.t


def motion(v=1.0, valid=True, stamp_s=WALL_S):
    return UGVMotionEstimate(stamp_s=stamp_s, v_x=v, a_x=0.0, omega_z=0.0, valid=valid)


@pytest.fixture
def net():
    clock = FakeClock()
    bus = InMemoryBus()
    wall = FakeClock(WALL_S)
    pub_side = InMemoryTransport(bus, fleet="f1", clock=clock, wall_clock=wall)
    sub_side = InMemoryTransport(bus, fleet="f1", clock=clock, wall_clock=wall)
    yield clock, pub_side, sub_side
    pub_side.close()
    sub_side.close()


def test_latest_sample_and_seq_stamping(net):
    clock, a, b = net
    sub = b.subscribe(MOTION, "u1")
    pub = a.publisher(MOTION, "u1")
    assert sub.latest is None and not sub.alive() and not sub.valid()
    for v in (1.0, 2.0, 3.0):
        pub.put(motion(v))
    assert sub.latest.v_x == 3.0 and sub.latest.seq == 2 and sub.count == 3
    assert sub.latest.sent_s is not None
    other = b.subscribe(MOTION, "u2")  # another robot: not delivered
    assert other.count == 0
    every = b.subscribe(MOTION, "*")
    pub.put(motion())
    assert every.count == 1


def test_alive_rate_valid_follow_the_stream(net):
    clock, a, b = net
    sub = b.subscribe(MOTION, "u1")
    pub = a.publisher(MOTION, "u1")
    for _ in range(60):  # 1.2 s at 50 Hz
        pub.put(motion())
        clock.t += PERIOD
    h = sub.health()
    assert h.alive and h.at_rate and h.sender_valid and h.seq_ok and h.valid
    assert h.rate_hz == pytest.approx(50.0, abs=1.5)
    clock.t += 10 * PERIOD  # silence: no longer alive
    assert not sub.alive() and not sub.valid()
    assert sub.age_s() == pytest.approx(10 * PERIOD + PERIOD)


def test_slow_stream_is_alive_but_not_at_rate(net):
    clock, a, b = net
    sub = b.subscribe(MOTION, "u1")
    pub = a.publisher(MOTION, "u1")
    for _ in range(40):  # 25 Hz
        pub.put(motion())
        clock.t += 2 * PERIOD
    h = sub.health()
    assert h.alive and not h.at_rate and not h.valid
    assert h.rate_hz == pytest.approx(25.0, abs=1.5)


def test_at_rate_needs_a_full_window(net):
    clock, a, b = net
    sub = b.subscribe(MOTION, "u1")
    pub = a.publisher(MOTION, "u1")
    for _ in range(10):
        pub.put(motion())
        clock.t += PERIOD
    assert sub.alive() and not sub.at_rate()


def test_sender_invalid_flag_makes_data_invalid(net):
    clock, a, b = net
    sub = b.subscribe(MOTION, "u1")
    pub = a.publisher(MOTION, "u1")
    for i in range(60):
        pub.put(motion(valid=i < 59))
        clock.t += PERIOD
    h = sub.health()
    assert h.alive and h.at_rate and not h.sender_valid and not h.valid


def test_sequence_numbers_must_rise(net):
    clock, a, b = net
    sub = b.subscribe(MOTION, "u1")
    key = MOTION.key("f1", "u1")
    for seq in (0, 1, 2, 5):  # 3 and 4 lost
        a.put_raw(key, motion().model_copy(update={"seq": seq}).encode())
    assert sub.seq_gaps == 2 and sub.seq_errors == 0 and sub.health().seq_ok
    a.put_raw(key, motion().model_copy(update={"seq": 5}).encode())  # repeated
    assert sub.seq_errors == 1 and not sub.health().seq_ok
    a.put_raw(key, motion().model_copy(update={"seq": 0}).encode())  # sender restarted
    assert sub.seq_errors == 2
    a.put_raw(key, motion().model_copy(update={"seq": 1}).encode())  # rising again
    assert sub.health().seq_ok


def test_malformed_payloads_are_counted_logged_not_raised(net, caplog):
    clock, a, b = net
    sub = b.subscribe(MOTION, "u1")
    pub = a.publisher(MOTION, "u1")
    key = MOTION.key("f1", "u1")
    pub.put(motion(1.0))
    with caplog.at_level(logging.WARNING, logger="common.transport"):
        for bad in (b"garbage", b"{}", b'{"stamp_s": 1, "v_x": 1}', WheelEncoderTicks(stamp_s=WALL_S, left_ticks=1, right_ticks=2).encode()):
            a.put_raw(key, bad)
    pub.put(motion(2.0))
    assert sub.decode_errors == 4 and sub.count == 2 and sub.latest.v_x == 2.0
    assert "cannot decode UGVMotionEstimate" in sub.last_error
    assert sub.counters()["decode_errors"] == 4
    assert len([r for r in caplog.records if "rejected" in r.getMessage()]) == 1  # rate-limited


def test_queue_drain_and_callbacks(net):
    clock, a, b = net
    got = []
    sub = b.subscribe(topic("ugv_encoders"), "u1", queue_size=3, on_message=got.append)
    boom = b.subscribe(topic("ugv_encoders"), "u1", on_message=lambda m: 1 / 0)  # a buggy consumer
    pub = a.publisher(topic("ugv_encoders"), "u1")
    for i in range(5):
        pub.put(WheelEncoderTicks(stamp_s=WALL_S + 0.01 * i, left_ticks=i, right_ticks=-i))
    assert [m.left_ticks for m in sub.drain()] == [2, 3, 4]  # bounded: oldest dropped
    assert sub.drain() == [] and len(got) == 5 and boom.count == 5
    with pytest.raises(RuntimeError, match="no queue"):
        boom.drain()


def test_publisher_rejects_the_wrong_type(net):
    _, a, _ = net
    with pytest.raises(TypeError, match="UGVMotionEstimate"):
        a.publisher(MOTION, "u1").put(WheelEncoderTicks(stamp_s=1, left_ticks=1, right_ticks=2))


def test_liveliness_tokens(net):
    _, a, b = net
    watch = b.watch_liveliness("ugv")
    token = a.declare_liveliness("ugv", "u1")
    assert watch.alive == {"copa/f1/alive/ugv/u1"}
    late = b.watch_liveliness("*", "u1")  # sees existing tokens (history)
    assert late.alive == {"copa/f1/alive/ugv/u1"}
    token.undeclare()
    assert watch.alive == set() and watch.wait_for("copa/f1/alive/ugv/u1", alive=False, timeout_s=0.1)
    assert not watch.wait_for("copa/f1/alive/ugv/u1", alive=True, timeout_s=0.05)


def test_policy_is_configurable():
    clock = FakeClock()
    bus = InMemoryBus()
    t = InMemoryTransport(bus, policy=SubscriptionPolicy(alive_periods=50.0), clock=clock, wall_clock=None)
    sub = t.subscribe(MOTION, "u1")
    t.publisher(MOTION, "u1").put(motion())
    clock.t += 0.5
    assert sub.alive()  # 0.5 s < 50 periods of 20 ms


def test_stamps_outside_the_window_are_rejected_counted_and_never_poison(net):
    clock, a, b = net
    sub = b.subscribe(MOTION, "u1")
    key = MOTION.key("f1", "u1")
    a.put_raw(key, motion(1.0).encode())
    future = motion(9.0, stamp_s=WALL_S + 1e6).model_copy(update={"seq": 1})
    stale = motion(8.0, stamp_s=WALL_S - 3600.0).model_copy(update={"seq": 2})
    just_ahead = motion(7.0, stamp_s=WALL_S + 0.1).model_copy(update={"seq": 3})
    for m in (future, stale):
        a.put_raw(key, m.encode())
    assert sub.stamp_errors == 2 and sub.decode_errors == 0 and sub.latest.v_x == 1.0
    assert "in the future" in sub.last_error or "old" in sub.last_error
    a.put_raw(key, just_ahead.encode())  # within max_stamp_future_s: accepted
    assert sub.latest.v_x == 7.0 and sub.counters()["stamp_errors"] == 2


def test_a_forged_huge_sequence_number_does_not_poison_the_stream(net):
    clock, a, b = net
    sub = b.subscribe(MOTION, "u1")
    key = MOTION.key("f1", "u1")
    for seq in (0, 1, 2**62, 3, 4):
        a.put_raw(key, motion().model_copy(update={"seq": seq}).encode())
    assert sub.seq_errors == 2 and sub.seq_gaps == 0  # the jump and the fall back
    assert sub.health().seq_ok  # 3 -> 4 rose again


def test_key_matching():
    assert key_matches("copa/f/ugv/*/motion", "copa/f/ugv/u1/motion")
    assert not key_matches("copa/f/ugv/*/motion", "copa/f/ugv/u1/x/motion")
    assert key_matches("copa/**", "copa/f/ugv/u1/motion")
    assert key_matches("copa/f/**/motion", "copa/f/motion")


def test_transport_config_validation_and_cli_overrides():
    import argparse

    from common.config import ConfigError, parse_config
    from common.transport import add_cli_arguments

    with pytest.raises(ConfigError, match="connect"):
        parse_config({"mode": "client"}, TransportConfig)
    with pytest.raises(ConfigError, match="listne"):
        parse_config({"listne": []}, TransportConfig)
    with pytest.raises(ConfigError, match="multicast_scouting"):
        parse_config({"multicast_scouting": True}, TransportConfig)
    with pytest.raises(ConfigError, match="tls"):
        parse_config({"listen": ["tcp/127.0.0.1:7447"]}, TransportConfig)  # security on: TLS only
    with pytest.raises(ConfigError, match="binds every interface"):
        parse_config({"listen": ["tls/0.0.0.0:7447"]}, TransportConfig)
    assert parse_config({"listen": ["tls/0.0.0.0:7447"], "listen_all_interfaces": True}, TransportConfig)
    p = argparse.ArgumentParser()
    add_cli_arguments(p)
    args = p.parse_args(["--fleet", "f9", "--listen", "tls/127.0.0.1:1", "--connect", "tls/127.0.0.1:2", "--no-multicast",
                         "--identity", "observer:o1"])
    cfg = config_from_cli(args, TransportConfig(gossip_scouting=False))
    assert cfg.fleet == "f9" and cfg.listen == ["tls/127.0.0.1:1"] and cfg.connect == ["tls/127.0.0.1:2"]
    assert cfg.multicast_scouting is False and cfg.gossip_scouting is False and cfg.security.identity == "observer/o1"
    args = p.parse_args(["--listen", "tcp/127.0.0.1:1"])
    with pytest.raises(ConfigError, match="listen"):  # overrides are validated like the file
        config_from_cli(args, TransportConfig())
