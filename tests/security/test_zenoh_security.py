"""Zenoh locked down, with real sessions on 127.0.0.1 (TLS, mutual authentication, access control
by certificate common name, common.security):

- a peer without a valid certificate (another CA's, none at all, or plain TCP) cannot connect:
  no data crosses, while a peer with the fleet's certificate gets through (the positive control);
- a peer with another robot's certificate cannot publish under that robot's keys, nor declare its
  liveliness token: the subscriber sees only the legitimate publisher;
- a forged UGVMotionEstimate from a third session (the simulator's or an observer's certificate,
  directly or through the UGV's own session) never reaches a subscriber;
- only the UAV's own identity can publish its commands (``copa uav land``).

Each "nothing arrives" check runs next to a legitimate stream on the same subscriber, so it
cannot pass because the subscriber is deaf.
"""

import json
import time

import pytest

from common.messages import UAVCommand, UGVMotionEstimate
from common.security import Identity
from common.topics import liveliness_key, topic
from common.transport import ZenohTransport
from sim.loopback import endpoint, free_tcp_port, make_test_pki, secure_config, wait_until

pytestmark = [pytest.mark.integration, pytest.mark.timeout(120)]

FLEET = "sec"
WINDOW_S = 1.5  # how long a forged stream runs beside the legitimate one
WAIT_S = 5.0
PACE_S = 0.02
LEGIT, FORGED = 1.0, 99.0  # v_x tags


@pytest.fixture(scope="module")
def pki(tmp_path_factory):
    d = tmp_path_factory.mktemp("pki")
    good = make_test_pki(d / "good", FLEET, "ugv1", extra=[Identity("uav", "uav1")])
    evil = make_test_pki(d / "evil", FLEET, "ugv1")  # same fleet name and CNs, another CA
    return good, evil


def session(pki_dir, who, listen=(), connect=()):
    return ZenohTransport(secure_config(FLEET, pki_dir, who, listen=list(listen), connect=list(connect)))


def motion(v):
    return UGVMotionEstimate(stamp_s=time.time(), v_x=v, a_x=0.0, omega_z=0.0)


def stream(pubs_values, seconds=WINDOW_S):
    """Publish each (publisher, v_x) every PACE_S for ``seconds``."""
    t_end = time.monotonic() + seconds
    while time.monotonic() < t_end:
        for pub, v in pubs_values:
            pub.put(motion(v))
        time.sleep(PACE_S)


@pytest.fixture
def observer(pki):
    good, _ = pki
    port = free_tcp_port()
    obs = session(good, "observer/obs1", listen=[endpoint(port)])
    got = []
    obs.subscribe(topic("ugv_motion"), "ugv1", on_message=lambda m: got.append(m.v_x))
    yield obs, port, got
    obs.close()


def raw_session(port, tls):
    import zenoh

    c = zenoh.Config()
    c.insert_json5("mode", '"peer"')
    c.insert_json5("scouting/multicast/enabled", "false")
    c.insert_json5("connect/endpoints", json.dumps([endpoint(port, "tls" if tls is not None else "tcp")]))
    if tls is not None:
        c.insert_json5("transport/link/tls", json.dumps(tls))
    return zenoh.open(c)


def test_a_peer_without_a_valid_certificate_cannot_connect(pki, observer):
    good, evil = pki
    obs, port, got = observer
    key = topic("ugv_motion").key(FLEET, "ugv1")
    impostor = session(evil, "ugv/ugv1", connect=[endpoint(port)])  # another CA, the UGV's name
    no_cert = raw_session(port, {"root_ca_certificate": str(good / "ca.pem"), "verify_name_on_connect": False})
    plain = raw_session(port, None)
    legit = session(good, "ugv/ugv1", connect=[endpoint(port)])
    try:
        forged = [impostor.publisher(topic("ugv_motion"), "ugv1"), no_cert.declare_publisher(key),
                  plain.declare_publisher(key)]
        pub = legit.publisher(topic("ugv_motion"), "ugv1")
        assert pub.wait_for_subscribers(WAIT_S)
        t_end = time.monotonic() + WINDOW_S
        while time.monotonic() < t_end:
            pub.put(motion(LEGIT))
            forged[0].put(motion(FORGED))
            for p in forged[1:]:
                p.put(motion(FORGED).encode())
            time.sleep(PACE_S)
        assert wait_until(lambda: len(got) >= 10, WAIT_S)
        assert set(got) == {LEGIT}
        assert not forged[0].has_subscribers()  # its link never came up
        assert not forged[1].matching_status.matching and not forged[2].matching_status.matching
    finally:
        for s in (impostor, legit):
            s.close()
        for s in (no_cert, plain):
            s.close()


def test_another_robots_certificate_cannot_publish_under_its_keys(pki, observer):
    good, _ = pki
    obs, port, got = observer
    watch = obs.watch_liveliness("ugv", "ugv1")
    legit = session(good, "ugv/ugv1", connect=[endpoint(port)])
    others = [session(good, who, connect=[endpoint(port)]) for who in ("uav/uav1", "sim/sim1")]
    try:
        pub = legit.publisher(topic("ugv_motion"), "ugv1")
        forged = [o.publisher(topic("ugv_motion"), "ugv1") for o in others]  # declared fine, denied on use
        assert pub.wait_for_subscribers(WAIT_S) and all(f.wait_for_subscribers(WAIT_S) for f in forged)
        tokens = [o.declare_liveliness("ugv", "ugv1") for o in others]
        stream([(pub, LEGIT)] + [(f, FORGED) for f in forged])
        assert len(got) >= 10 and set(got) == {LEGIT}
        assert liveliness_key(FLEET, "ugv", "ugv1") not in watch.alive  # their tokens were denied
        token = legit.declare_liveliness("ugv", "ugv1")
        assert watch.wait_for(token.key, alive=True, timeout_s=WAIT_S)
        del tokens
    finally:
        for s in (legit, *others):
            s.close()


def test_a_forged_motion_estimate_through_the_ugvs_own_session_never_reaches_a_subscriber(pki):
    """The third session connects only to the UGV agent's session (as an attacker on the robot's
    network would); the subscriber is connected to the UGV too."""
    good, _ = pki
    port = free_tcp_port()
    ugv = session(good, "ugv/ugv1", listen=[endpoint(port)])
    obs = session(good, "observer/obs1", connect=[endpoint(port)])
    third = session(good, "observer/obs1", connect=[endpoint(port)])  # a valid certificate, not the UGV's
    try:
        got = []
        obs.subscribe(topic("ugv_motion"), "ugv1", on_message=lambda m: got.append(m.v_x))
        pub, forged = ugv.publisher(topic("ugv_motion"), "ugv1"), third.publisher(topic("ugv_motion"), "ugv1")
        assert pub.wait_for_subscribers(WAIT_S)
        stream([(pub, LEGIT), (forged, FORGED)])
        assert len(got) >= 10 and set(got) == {LEGIT}
    finally:
        for s in (third, obs, ugv):
            s.close()


def test_only_the_uavs_own_identity_publishes_its_commands(pki):
    good, _ = pki
    port = free_tcp_port()
    uav = session(good, "uav/uav1", listen=[endpoint(port)])  # the UAV agent
    land_tool = session(good, "uav/uav1", connect=[endpoint(port)])  # `copa uav land` with the UAV's identity
    ugv = session(good, "ugv/ugv1", connect=[endpoint(port)])
    sim = session(good, "sim/sim1", connect=[endpoint(port)])
    try:
        got = []
        uav.subscribe(topic("uav_command"), "uav1", on_message=lambda m: got.append(m.reason))
        pubs = {name: s.publisher(topic("uav_command"), "uav1") for name, s in
                (("tool", land_tool), ("ugv", ugv), ("sim", sim))}
        assert all(p.wait_for_subscribers(WAIT_S) for p in pubs.values())
        t_end = time.monotonic() + WINDOW_S
        while time.monotonic() < t_end:
            for name, p in pubs.items():
                p.put(UAVCommand(stamp_s=time.time(), command="land", reason=name))
            time.sleep(5 * PACE_S)
        assert got and set(got) == {"tool"}
    finally:
        for s in (sim, ugv, land_tool, uav):
            s.close()
