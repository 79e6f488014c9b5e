"""ZenohTransport in one process: two peer sessions on 127.0.0.1 (explicit endpoints, no
multicast): publish/subscribe with QoS, malformed payloads counted, matching, liveliness."""

import json
import time

import pytest

from common.messages import UGVMotionEstimate
from common.topics import TOPICS, topic
from common.transport import TransportConfig, ZenohTransport, zenoh_config
from sim.loopback import endpoint, free_tcp_port, wait_until

pytestmark = pytest.mark.integration

WAIT_S = 5.0
PACE_S = 0.002
MAX_DROPPED = 2


@pytest.fixture
def pair():
    port = free_tcp_port()
    a = ZenohTransport(TransportConfig(fleet="zt", listen=[endpoint(port)]))
    b = None
    try:
        b = ZenohTransport(TransportConfig(fleet="zt", connect=[endpoint(port)]))
        yield a, b
    finally:
        if b is not None:
            b.close()
        a.close()


def test_pub_sub_malformed_matching_and_liveliness(pair):
    a, b = pair
    pub = a.publisher(topic("ugv_motion"), "u1")
    assert not pub.has_subscribers()
    sub = b.subscribe(topic("ugv_motion"), "u1", queue_size=100)
    watch = b.watch_liveliness("ugv")
    assert pub.wait_for_subscribers(WAIT_S)
    n = 10
    for v in range(n):
        pub.put(UGVMotionEstimate(stamp_s=1.0, v_x=float(v), a_x=0.0, omega_z=0.0))
        time.sleep(PACE_S)
    a.put_raw(topic("ugv_motion").key("zt", "u1"), b"\x00not a message")
    # control QoS is congestion DROP: on a starved CPU zenoh may drop a sample rather than queue it
    assert wait_until(lambda: sub.decode_errors == 1 and sub.count >= n - MAX_DROPPED, WAIT_S), sub.counters()
    got = sub.drain()
    seqs = [m.seq for m in got]
    assert seqs == sorted(set(seqs)) and all(m.v_x == m.seq for m in got)
    assert sub.seq_errors == 0 and sub.seq_gaps == (seqs[-1] + 1 - len(seqs)) - seqs[0]
    token = a.declare_liveliness("ugv", "u1")
    assert watch.wait_for(token.key, alive=True, timeout_s=WAIT_S)
    token.undeclare()
    assert watch.wait_for(token.key, alive=False, timeout_s=WAIT_S)


def test_every_topic_declares_with_its_qos(pair):
    a, _ = pair
    for name, t in TOPICS.items():
        a.publisher(t, "r1")  # priority / congestion / express accepted by zenoh


def test_zenoh_config_from_fields_and_file(tmp_path):
    cfg = TransportConfig(listen=["tcp/127.0.0.1:7000"], connect=["tcp/127.0.0.1:7001"], multicast_scouting=False)
    zc = zenoh_config(cfg)
    assert json.loads(zc.get_json("mode")) == "peer"
    assert json.loads(zc.get_json("listen/endpoints")) == ["tcp/127.0.0.1:7000"]
    assert json.loads(zc.get_json("scouting/multicast/enabled")) is False
    f = tmp_path / "z.json5"
    f.write_text('{ mode: "client", connect: { endpoints: ["tcp/10.0.0.1:7447"] } }')
    zc = zenoh_config(TransportConfig(mode="client", zenoh_config_file=str(f)))
    assert json.loads(zc.get_json("connect/endpoints")) == ["tcp/10.0.0.1:7447"]
    assert json.loads(zc.get_json("mode")) == "client"


@pytest.mark.parametrize("name", ["pair-ugv.json5", "pair-uav.json5", "fleet-client.json5", "fleet-router.json5"])
def test_deploy_configs_parse(name):
    import zenoh

    from common.config import REPO_ROOT

    zenoh.Config.from_file(str(REPO_ROOT / "deploy" / "zenoh" / name))


def test_client_mode_through_a_router():
    """Two client-mode transports through a router-mode session (stands in for zenohd, which is
    not installable here): data and liveliness go through the router."""
    import zenoh

    port = free_tcp_port()
    rc = zenoh.Config()
    rc.insert_json5("mode", '"router"')
    rc.insert_json5("listen/endpoints", json.dumps([endpoint(port)]))
    rc.insert_json5("scouting/multicast/enabled", "false")
    router = zenoh.open(rc)
    made = []
    try:
        for _ in range(2):
            made.append(ZenohTransport(TransportConfig(fleet="rt", mode="client", connect=[endpoint(port)])))
        a, b = made
        sub = b.subscribe(topic("ugv_motion"), "u1")
        watch = b.watch_liveliness("ugv")
        pub = a.publisher(topic("ugv_motion"), "u1")
        assert pub.wait_for_subscribers(WAIT_S)
        pub.put(UGVMotionEstimate(stamp_s=1.0, v_x=1.0, a_x=0.0, omega_z=0.0))
        assert wait_until(lambda: sub.count == 1, WAIT_S)
        token = a.declare_liveliness("ugv", "u1")
        assert watch.wait_for(token.key, alive=True, timeout_s=WAIT_S)
        a.close()  # the agent's session ends: its token goes
        assert watch.wait_for(token.key, alive=False, timeout_s=WAIT_S)
    finally:
        for t in made:
            t.close()
        router.close()
