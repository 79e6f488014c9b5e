"""common.security without sessions: the PKI that ``copa deploy certs`` makes (layout, 0600 keys,
CN = role/id, SANs, extending a fleet), the fleet's access control, the checks that refuse an
unsafe effective config, and the shipped configs (deploy/zenoh/*.json5 equal to the generator,
locked down; configs/ugv.yaml and deploy/ugv-robot.yaml with security on)."""

import json
import stat
import subprocess

import pytest
from cryptography import x509
from cryptography.x509.oid import NameOID

from common.config import REPO_ROOT, ConfigError
from common.security import (
    Identity,
    SecurityConfig,
    check_acl_fleet,
    check_effective,
    deploy_zenoh_files,
    fleet_acl,
    make_pki,
    security_files,
)
from sim.loopback import copa_command

FLEET = "f1"


def mode(p):
    return stat.S_IMODE(p.stat().st_mode)


@pytest.fixture(scope="module")
def pki(tmp_path_factory):
    d = tmp_path_factory.mktemp("pki") / "f1"
    make_pki(d, FLEET, [Identity.parse(s) for s in ("ugv:ugv1@192.168.10.2,ugv1.lan", "uav:uav1", "sim:sim1",
                                                      "observer:obs1")])
    return d


def test_layout_modes_and_names(pki):
    names = sorted(p.name for p in pki.iterdir())
    assert names == sorted(["ca.pem", "ca.key", "acl.json", "fleet.json"] + [
        f"{s}.{e}" for s in ("ugv-ugv1", "uav-uav1", "sim-sim1", "observer-obs1") for e in ("pem", "key")])
    assert mode(pki) == 0o700 and mode(pki / "ca.key") == 0o600
    assert all(mode(p) == 0o600 for p in pki.glob("*.key"))
    ca = x509.load_pem_x509_certificate((pki / "ca.pem").read_bytes())
    cert = x509.load_pem_x509_certificate((pki / "ugv-ugv1.pem").read_bytes())
    assert cert.subject.get_attributes_for_oid(NameOID.COMMON_NAME)[0].value == "ugv/ugv1"
    assert cert.issuer == ca.subject and "f1" in ca.subject.rfc4514_string()
    cert.verify_directly_issued_by(ca)
    san = cert.extensions.get_extension_for_class(x509.SubjectAlternativeName).value
    assert {"localhost", "ugv1", "ugv1.local", "ugv1.lan"} <= set(san.get_values_for_type(x509.DNSName))
    assert {"127.0.0.1", "192.168.10.2"} <= {str(a) for a in san.get_values_for_type(x509.IPAddress)}
    fleet = json.loads((pki / "fleet.json").read_text())
    assert fleet["fleet"] == FLEET and {i["cn"] for i in fleet["identities"]} == {
        "ugv/ugv1", "uav/uav1", "sim/sim1", "observer/obs1"}


def test_extending_a_fleet_keeps_its_ca_and_identities(pki, tmp_path):
    import shutil

    d = tmp_path / "pki"
    shutil.copytree(pki, d)
    before = {p.name: p.read_bytes() for p in d.glob("*.pem")}
    rep = make_pki(d, FLEET, [Identity("ugv", "ugv2"), Identity("ugv", "ugv1")])
    assert [i.cn for i in rep.created] == ["ugv/ugv2"] and not rep.ca_created
    assert all((d / n).read_bytes() == b for n, b in before.items())  # nothing reissued
    cert = x509.load_pem_x509_certificate((d / "ugv-ugv2.pem").read_bytes())
    cert.verify_directly_issued_by(x509.load_pem_x509_certificate((d / "ca.pem").read_bytes()))
    assert "ugv/ugv2" in (d / "acl.json").read_text()
    with pytest.raises(ConfigError, match="fleet 'f1', not 'f2'"):
        make_pki(d, "f2", [Identity("ugv", "ugv3")])


@pytest.mark.parametrize("bad", ["ugv", "pilot:p1", "ugv:a/b", "ugv:", "ugv:u1@bad host", 7])
def test_bad_identities(bad):
    with pytest.raises(ValueError):
        Identity.parse(bad)


def rules_of(acl, stem):
    ids = [r for p in acl["policies"] if stem in p["subjects"] for r in p["rules"]]
    return {r["id"]: r for r in acl["rules"] if r["id"] in ids}


def test_fleet_acl_denies_by_default_and_scopes_each_identity():
    acl = fleet_acl("f", [Identity("ugv", "u1"), Identity("uav", "a1"), Identity("sim", "s1"),
                          Identity("observer", "o1")])
    assert acl["enabled"] is True and acl["default_permission"] == "deny"
    assert {s["id"]: s["cert_common_names"] for s in acl["subjects"]} == {
        "ugv-u1": ["ugv/u1"], "uav-a1": ["uav/a1"], "sim-s1": ["sim/s1"], "observer-o1": ["observer/o1"]}
    ugv = rules_of(acl, "ugv-u1")
    assert ugv["publish-ugv-u1"]["key_exprs"] == ["copa/f/ugv/u1/**"]
    assert ugv["publish-ugv-u1"]["flows"] == ["ingress"]
    assert ugv["alive-ugv-u1"]["key_exprs"] == ["copa/f/alive/ugv/u1"]
    assert rules_of(acl, "uav-a1")["publish-uav-a1"]["key_exprs"] == ["copa/f/uav/a1/**"]  # cmd included
    sim = rules_of(acl, "sim-s1")["publish-sim-s1"]["key_exprs"]
    assert sim == ["copa/f/sim/**", "copa/f/ugv/*/encoders", "copa/f/uav/*/camera"]
    assert set(rules_of(acl, "observer-o1")) == {"read", "send"}  # publishes nothing
    assert rules_of(acl, "ugv-u1")["send"]["flows"] == ["egress"]


def test_an_acl_of_another_fleet_is_refused_not_silently_denying_everything():
    acl = fleet_acl("default", [Identity("ugv", "u1")])
    check_acl_fleet(acl, "default", "acl.json")
    with pytest.raises(ConfigError, match="for fleet\\(s\\) default, not 'dev'"):
        check_acl_fleet(acl, "dev", "acl.json")


def test_the_effective_config_checks_refuse_what_is_unsafe():
    acl = fleet_acl("f", [Identity("ugv", "u1")])

    def cfg(**over):
        c = {"mode": "peer", "listen": {"endpoints": ["tls/127.0.0.1:7447"]}, "connect": {"endpoints": []},
             "scouting": {"multicast": {"enabled": False}},
             "transport": {"link": {"protocols": ["tls"], "tls": {"enable_mtls": True}}}, "access_control": acl}
        c.update(over)
        return c

    check_effective(cfg(), secure=True, listen_all_interfaces=False)
    bad = {
        "binds every interface": cfg(listen={"endpoints": ["tls/0.0.0.0:7447"]}),
        "every endpoint is tls": cfg(connect={"endpoints": ["tcp/10.0.0.2:7447"]}),
        "protocols": cfg(transport={"link": {"protocols": ["tls", "tcp"], "tls": {"enable_mtls": True}}}),
        "enable_mtls": cfg(transport={"link": {"protocols": ["tls"], "tls": {"enable_mtls": False}}}),
        "multicast": cfg(scouting={"multicast": {"enabled": None}}),  # zenoh's default is on
        "default_permission": cfg(access_control={**acl, "default_permission": "allow"}),
        "enabled must be true": cfg(access_control={**acl, "enabled": False}),
    }
    for what, c in bad.items():
        with pytest.raises(ConfigError, match=what):
            check_effective(c, secure=True, listen_all_interfaces=False)
    check_effective(cfg(listen={"endpoints": {"peer": ["tls/[::]:7447"]}}), secure=True, listen_all_interfaces=True)
    with pytest.raises(ConfigError, match="binds every interface"):  # zenoh's own default, per mode
        check_effective(cfg(listen={"endpoints": {"peer": ["tcp/[::]:0"]}}), secure=False, listen_all_interfaces=False)
    with pytest.raises(ConfigError, match="only with loopback"):
        check_effective(cfg(connect={"endpoints": ["tcp/10.1.1.1:7447"]}), secure=False, listen_all_interfaces=False)


def test_security_files_are_checked_and_named(pki, tmp_path):
    files = security_files(SecurityConfig(pki_dir=str(pki)), ("ugv", "ugv1"))
    assert files.certificate.name == "ugv-ugv1.pem" and files.acl["default_permission"] == "deny"
    with pytest.raises(ConfigError, match="pki_dir: no such directory"):
        security_files(SecurityConfig(pki_dir=str(tmp_path / "none")), ("ugv", "ugv1"))
    with pytest.raises(ConfigError, match="security.certificate: no such file"):
        security_files(SecurityConfig(pki_dir=str(pki)), ("ugv", "ugv9"))
    with pytest.raises(ConfigError, match="identity"):
        security_files(SecurityConfig(pki_dir=str(pki)), None)
    import shutil

    d = tmp_path / "loose"
    shutil.copytree(pki, d)
    (d / "ugv-ugv1.key").chmod(0o644)
    with pytest.raises(ConfigError, match="private_key.*readable by others"):
        security_files(SecurityConfig(pki_dir=str(d)), ("ugv", "ugv1"))
    (d / "ugv-ugv1.key").chmod(0o600)
    (d / "acl.json").write_text(json.dumps({**files.acl, "default_permission": "allow"}))
    with pytest.raises(ConfigError, match="default_permission"):
        security_files(SecurityConfig(pki_dir=str(d)), ("ugv", "ugv1"))


def strip_comments(text):
    return json.loads("\n".join(line for line in text.splitlines() if not line.lstrip().startswith("//")))


@pytest.mark.parametrize("name", sorted(deploy_zenoh_files()))
def test_shipped_zenoh_configs_are_the_generators_and_locked_down(name):
    import zenoh

    path = REPO_ROOT / "deploy" / "zenoh" / name
    assert path.read_bytes() == deploy_zenoh_files()[name], f"regenerate {path} (common.security.deploy_zenoh_files)"
    zenoh.Config.from_file(str(path))  # zenoh parses it
    cfg = strip_comments(path.read_text())
    check_effective(cfg, secure=True, listen_all_interfaces=False)
    assert all("127.0.0.1" in e for e in cfg["listen"]["endpoints"])  # loopback until the file says otherwise


def test_shipped_agent_configs_have_security_on():
    from ugv_agent.config import load_agent_config

    for path in ("ugv.yaml", REPO_ROOT / "deploy" / "ugv-robot.yaml"):
        cfg = load_agent_config(path)
        assert cfg.transport.security.enabled and cfg.transport.security.verify_name_on_connect
        assert not cfg.transport.listen_all_interfaces and not cfg.transport.multicast_scouting
        assert all(e.startswith("tls/") for e in cfg.transport.listen + cfg.transport.connect)


def test_copa_deploy_certs_command(tmp_path):
    r = subprocess.run(copa_command() + ["deploy", "certs", "--out", str(tmp_path / "p"), "--fleet", "f9",
                                         "--robots", "ugv:ugv1", "router:r1"],
                       cwd=REPO_ROOT, capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    assert "2 new identities" in r.stdout and (tmp_path / "p" / "zenohd-r1.json5").exists()
    router = strip_comments((tmp_path / "p" / "zenohd-r1.json5").read_text())
    check_effective(router, secure=True, listen_all_interfaces=False)
    r = subprocess.run(copa_command() + ["deploy", "certs", "--out", str(tmp_path / "p"), "--fleet", "other",
                                         "--robots", "ugv:ugv2"], cwd=REPO_ROOT, capture_output=True, text=True,
                       timeout=60)
    assert r.returncode == 2 and "fleet 'f9'" in r.stderr and "Traceback" not in r.stderr
