"""ZenohTransport in one process: two peer sessions on 127.0.0.1 (explicit endpoints, no
multicast, TLS + mutual authentication + access control from a test PKI): publish/subscribe with
QoS, malformed payloads counted, matching, liveliness, client mode through a router."""

import json
import time

import pytest

from common.messages import UGVMotionEstimate
from common.topics import TOPICS, topic
from common.config import ConfigError
from common.security import Identity, SecurityConfig, zenohd_config
from common.transport import TransportConfig, ZenohTransport, zenoh_config
from sim.loopback import endpoint, free_tcp_port, make_test_pki, secure_config, wait_until

pytestmark = pytest.mark.integration

WAIT_S = 5.0
PACE_S = 0.002
MAX_DROPPED = 2


ROUTER = Identity("router", "r1")


@pytest.fixture(scope="module")
def pki(tmp_path_factory):
    d = tmp_path_factory.mktemp("pki")
    make_test_pki(d / "zt", "zt", "u1")
    make_test_pki(d / "rt", "rt", "u1", extra=[ROUTER])
    return d


@pytest.fixture
def pair(pki):
    port = free_tcp_port()
    a = ZenohTransport(secure_config("zt", pki / "zt", "ugv/u1", listen=[endpoint(port)]))
    b = None
    try:
        b = ZenohTransport(secure_config("zt", pki / "zt", "observer/obs1", connect=[endpoint(port)]))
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
        pub.put(UGVMotionEstimate(stamp_s=time.time(), v_x=float(v), a_x=0.0, omega_z=0.0))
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


def test_zenoh_config_from_fields_and_file(tmp_path, pki):
    cfg = secure_config("zt", pki / "zt", "ugv/u1", listen=["tls/127.0.0.1:7000"], connect=["tls/127.0.0.1:7001"])
    zc = zenoh_config(cfg)
    assert json.loads(zc.get_json("mode")) == "peer"
    assert json.loads(zc.get_json("listen/endpoints")) == ["tls/127.0.0.1:7000"]
    assert json.loads(zc.get_json("scouting/multicast/enabled")) is False
    assert json.loads(zc.get_json("transport/link/protocols")) == ["tls"]
    tls = json.loads(zc.get_json("transport/link/tls"))
    assert tls["enable_mtls"] is True and tls["listen_certificate"].endswith("ugv-u1.pem")
    assert json.loads(zc.get_json("access_control"))["default_permission"] == "deny"
    f = tmp_path / "z.json5"
    f.write_text('{ mode: "client", connect: { endpoints: ["tls/10.0.0.1:7447"] } }')
    zc = zenoh_config(TransportConfig(fleet="zt", mode="client", zenoh_config_file=str(f),
                                      security=SecurityConfig(pki_dir=str(pki / "zt"), identity="ugv/u1")))
    assert json.loads(zc.get_json("connect/endpoints")) == ["tls/10.0.0.1:7447"]
    assert json.loads(zc.get_json("mode")) == "client"
    f.write_text('{ mode: "peer", listen: { endpoints: ["tcp/0.0.0.0:7447"] } }')  # an unsafe file is refused
    with pytest.raises(ConfigError, match="binds every interface"):
        zenoh_config(TransportConfig(fleet="zt", zenoh_config_file=str(f), security=SecurityConfig(
            pki_dir=str(pki / "zt"), identity="ugv/u1")))


def test_insecure_sessions_only_on_loopback(pki):
    off = SecurityConfig(enabled=False)
    port = free_tcp_port()
    a = ZenohTransport(TransportConfig(fleet="zt", listen=[endpoint(port, "tcp")], security=off))
    b = ZenohTransport(TransportConfig(fleet="zt", connect=[endpoint(port, "tcp")], security=off))
    try:
        sub = b.subscribe(topic("ugv_motion"), "u1")
        pub = a.publisher(topic("ugv_motion"), "u1")
        assert pub.wait_for_subscribers(WAIT_S)
        pub.put(UGVMotionEstimate(stamp_s=time.time(), v_x=1.0, a_x=0.0, omega_z=0.0))
        assert wait_until(lambda: sub.count == 1, WAIT_S)
    finally:
        b.close()
        a.close()
    with pytest.raises(ValueError, match="only on loopback"):
        TransportConfig(connect=["tcp/10.0.0.1:7447"], security=off)


@pytest.mark.parametrize("name", ["pair-ugv.json5", "pair-uav.json5", "fleet-client.json5", "fleet-router.json5"])
def test_deploy_configs_parse(name):
    import zenoh

    from common.config import REPO_ROOT

    zenoh.Config.from_file(str(REPO_ROOT / "deploy" / "zenoh" / name))


def test_client_mode_through_a_router(pki):
    """Two client-mode transports through a router-mode session (stands in for zenohd, which is
    not installable here; the same locked-down config as deploy/zenoh/fleet-router.json5): data
    and liveliness go through the router."""
    import zenoh

    port = free_tcp_port()
    acl = json.loads((pki / "rt" / "acl.json").read_text())
    rcfg = zenohd_config("rt", acl, str(pki / "rt"), ROUTER, listen=[endpoint(port)])
    router = zenoh.open(zenoh.Config.from_json5(json.dumps(rcfg)))
    made = []
    try:
        for who in ("ugv/u1", "observer/obs1"):
            cfg = secure_config("rt", pki / "rt", who, connect=[endpoint(port)]).model_copy(update={"mode": "client"})
            made.append(ZenohTransport(cfg))
        a, b = made
        sub = b.subscribe(topic("ugv_motion"), "u1")
        watch = b.watch_liveliness("ugv")
        pub = a.publisher(topic("ugv_motion"), "u1")
        assert pub.wait_for_subscribers(WAIT_S)
        pub.put(UGVMotionEstimate(stamp_s=time.time(), v_x=1.0, a_x=0.0, omega_z=0.0))
        assert wait_until(lambda: sub.count == 1, WAIT_S)
        token = a.declare_liveliness("ugv", "u1")
        assert watch.wait_for(token.key, alive=True, timeout_s=WAIT_S)
        a.close()  # the agent's session ends: its token goes
        assert watch.wait_for(token.key, alive=False, timeout_s=WAIT_S)
    finally:
        for t in made:
            t.close()
        router.close()
