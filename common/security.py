"""Zenoh locked down: TLS with mutual authentication from a private CA, access control per
certificate common name, and the checks that refuse an unsafe effective configuration.

Identities. Every process has one: ``<role>/<id>`` (the certificate's common name, CN), role one
of ``ROLES``, id a key chunk (letters, digits, '_', '-'). A fleet has its own CA (made by
``copa deploy certs``, CN ``copa fleet <fleet> CA``); a certificate of another fleet's CA cannot
connect, so CNs need only be unique within a fleet.

What each role may publish (``access rights``; everyone in the fleet may subscribe to
``copa/<fleet>/**`` and watch liveliness):

==========  ====================================================  ===============================
role        put / delete                                          liveliness token
==========  ====================================================  ===============================
ugv/<id>    ``copa/<fleet>/ugv/<id>/**``                          ``copa/<fleet>/alive/ugv/<id>``
uav/<id>    ``copa/<fleet>/uav/<id>/**`` (its ``cmd`` included:   ``copa/<fleet>/alive/uav/<id>``
            only the UAV's own identity may command it)
sim/<id>    ``copa/<fleet>/sim/**`` and the sensor topics a       ``copa/<fleet>/alive/<r>/*`` for
            simulator stands in for, of every robot               r in ``SIM_LIVELINESS_ROLES``
            (``SIM_STANDIN_TOPICS``: encoders, camera); never an
            agent's output (motion, status, forecast, cmd)
observer    nothing (monitors, the Rerun bridge, tests)           none
router      ``copa/<fleet>/**`` (zenohd forwards for everyone     ``copa/<fleet>/alive/**``
            and enforces these same rules on its clients)
==========  ====================================================  ===============================

A simulator certificate can write any robot's encoder ticks and camera frames: issue ``sim``
identities only in simulation fleets (their own CA), never in a fleet with real robots.

Every process applies the fleet's rules (``acl.json``, written by ``copa deploy certs``) to what
it receives (ingress) and sends (egress), with ``default_permission: deny``: a message is
dropped unless an allow rule names its sender's CN, its kind and its key.

PKI directory (``copa deploy certs --out DIR``; on a robot ``/etc/copa/pki``, on a developer's
machine ``~/.copa/pki``, the default of ``SecurityConfig.pki_dir``)::

    ca.pem                 the fleet's CA certificate (every machine)
    ca.key                 the CA's private key (0600; keep it off the robots)
    acl.json               the fleet's access control (every machine and zenohd)
    fleet.json             the fleet and its identities (to add robots later)
    <role>-<id>.pem        an identity's certificate (SANs: localhost, 127.0.0.1, ::1, <id>,
                           <id>.local and the hosts given)
    <role>-<id>.key        its private key (0600)
    zenohd-<id>.json5      for each router identity: a complete zenohd config
"""

from __future__ import annotations

import datetime
import ipaddress
import json
import os
import re
import stat
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable, Literal

from pydantic import field_validator

from common.config import REPO_ROOT, ConfigError, StrictModel
from common.topics import ROOT, check_id, topic

ROLES = ("ugv", "uav", "sim", "observer", "router")
SIM_LIVELINESS_ROLES = ("sim", "sim_ugv", "sim_vehicle")
"""Roles under which simulator nodes declare liveliness tokens (``copa/<fleet>/alive/<role>/<id>``)."""
SIM_STANDIN_TOPICS = ("ugv_encoders", "uav_camera")
"""Sensor topics a simulator publishes for the robots it simulates."""

CA_FILE, CA_KEY_FILE, ACL_FILE, FLEET_FILE = "ca.pem", "ca.key", "acl.json", "fleet.json"
DEFAULT_PKI_DIR = "~/.copa/pki"
"""Where a session looks for its PKI unless its config says (a developer's machine)."""
ROBOT_PKI_DIR = "/etc/copa/pki"
"""Where the robots keep it (deploy/ugv-robot.yaml, deploy/zenoh/*.json5)."""
MESSAGES_READ = ["declare_subscriber", "declare_liveliness_subscriber", "liveliness_query"]
MESSAGES_SEND = ["put", "delete", "liveliness_token"]
WILDCARD_HOSTS = {"0.0.0.0", "::", "[::]", "*", ""}
_ENDPOINT_RE = re.compile(r"^(?P<proto>[a-z0-9\-]+)/(?P<addr>[^#?]*)(?P<rest>[#?].*)?$")


# --------------------------------------------------------------------------------------------
# Identities
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Identity:
    """One process's identity: ``role``/``id``; ``hosts``: extra DNS names / IPs for its
    certificate's SANs (the names peers connect to it by)."""

    role: str
    id: str
    hosts: tuple[str, ...] = ()

    def __post_init__(self):
        if self.role not in ROLES:
            raise ValueError(f"role {self.role!r}: expected one of {', '.join(ROLES)}")
        check_id(self.id, f"{self.role} id")
        for h in self.hosts:
            if not h or len(h) > 253 or not re.match(r"^[A-Za-z0-9.\-:_]+$", h):
                raise ValueError(f"host {h!r} of {self.cn}: expected a DNS name or an IP address")

    @property
    def cn(self) -> str:
        """The certificate's common name, ``<role>/<id>``."""
        return f"{self.role}/{self.id}"

    @property
    def stem(self) -> str:
        """File name stem in the PKI directory, ``<role>-<id>``."""
        return f"{self.role}-{self.id}"

    @classmethod
    def parse(cls, text: str) -> "Identity":
        """``role:id`` or ``role/id``, optionally ``@host[,host...]`` (SANs)."""
        if not isinstance(text, str):
            raise ValueError(f"identity {text!r}: expected ROLE:ID[@HOST,...]")
        spec, _, hosts = text.partition("@")
        role, sep, rid = spec.replace("/", ":").partition(":")
        if not sep:
            raise ValueError(f"identity {text!r}: expected ROLE:ID[@HOST,...] with ROLE one of {', '.join(ROLES)}")
        return cls(role, rid, tuple(h for h in hosts.split(",") if h) if hosts else ())


def publish_keys(fleet: str, ident: Identity) -> list[str]:
    """Key expressions ``ident`` may put/delete on (see the module docstring)."""
    f = f"{ROOT}/{check_id(fleet, 'fleet')}"
    if ident.role in ("ugv", "uav"):
        return [f"{f}/{ident.role}/{ident.id}/**"]
    if ident.role == "sim":
        return [f"{f}/sim/**"] + [topic(name).key_any_robot(fleet) for name in SIM_STANDIN_TOPICS]
    if ident.role == "router":
        return [f"{f}/**"]
    return []


def liveliness_keys(fleet: str, ident: Identity) -> list[str]:
    """Key expressions ``ident`` may declare liveliness tokens on."""
    f = f"{ROOT}/{check_id(fleet, 'fleet')}/alive"
    if ident.role in ("ugv", "uav"):
        return [f"{f}/{ident.role}/{ident.id}"]
    if ident.role == "sim":
        return [f"{f}/{r}/*" for r in SIM_LIVELINESS_ROLES]
    if ident.role == "router":
        return [f"{f}/**"]
    return []


def fleet_acl(fleet: str, identities: Iterable[Identity]) -> dict[str, Any]:
    """Zenoh's ``access_control`` section for a fleet (the module docstring's table)."""
    idents = sorted(set(Identity(i.role, i.id) for i in identities), key=lambda i: (i.role, i.id))
    if not idents:
        raise ValueError("a fleet needs at least one identity")
    everything = f"{ROOT}/{check_id(fleet, 'fleet')}/**"
    rules: list[dict[str, Any]] = [
        {"id": "read", "messages": MESSAGES_READ, "flows": ["ingress", "egress"], "permission": "allow",
         "key_exprs": [everything]},
        {"id": "send", "messages": MESSAGES_SEND, "flows": ["egress"], "permission": "allow",
         "key_exprs": [everything]},
    ]
    subjects = [{"id": i.stem, "cert_common_names": [i.cn]} for i in idents]
    policies: list[dict[str, Any]] = [{"id": "members", "rules": ["read", "send"], "subjects": [i.stem for i in idents]}]
    for i in idents:
        own: list[str] = []
        keys = publish_keys(fleet, i)
        if keys:
            rules.append({"id": f"publish-{i.stem}", "messages": ["put", "delete"], "flows": ["ingress"],
                          "permission": "allow", "key_exprs": keys})
            own.append(f"publish-{i.stem}")
        alive = liveliness_keys(fleet, i)
        if alive:
            rules.append({"id": f"alive-{i.stem}", "messages": ["liveliness_token"], "flows": ["ingress"],
                          "permission": "allow", "key_exprs": alive})
            own.append(f"alive-{i.stem}")
        if own:
            policies.append({"id": f"own-{i.stem}", "rules": own, "subjects": [i.stem]})
    return {"enabled": True, "default_permission": "deny", "rules": rules, "subjects": subjects, "policies": policies}


def check_acl_fleet(acl: dict[str, Any], fleet: str, source: str) -> None:
    """The ACL must be the fleet's: its rules name ``copa/<fleet>/...`` (else every message of
    this session would be denied, silently)."""
    prefix = f"{ROOT}/{fleet}/"
    keys = [k for r in acl.get("rules") or [] if isinstance(r, dict) for k in r.get("key_exprs") or []]
    if not any(isinstance(k, str) and k.startswith(prefix) for k in keys):
        fleets = sorted({k.split("/")[1] for k in keys if isinstance(k, str) and k.count("/") >= 2})
        raise ConfigError(f"{source}: the access control is for fleet(s) {', '.join(fleets) or '?'}, "
                          f"not {fleet!r} (transport.fleet / --fleet, or the PKI of that fleet)")


def check_acl(acl: Any, source: str) -> dict[str, Any]:
    """An ``access_control`` section that is on and denies by default, else ConfigError."""
    if not isinstance(acl, dict):
        raise ConfigError(f"{source}: access control must be a JSON object")
    if acl.get("enabled") is not True:
        raise ConfigError(f"{source}: access_control.enabled must be true")
    if acl.get("default_permission") != "deny":
        raise ConfigError(f"{source}: access_control.default_permission must be 'deny'")
    for k in ("rules", "subjects", "policies"):
        if not isinstance(acl.get(k), list):
            raise ConfigError(f"{source}: access_control.{k} must be a list")
    return acl


# --------------------------------------------------------------------------------------------
# Configuration
# --------------------------------------------------------------------------------------------


class SecurityConfig(StrictModel):
    """TLS with mutual authentication and access control of a Zenoh session (``transport.security``).

    enabled: false only for sessions whose every endpoint is on loopback (unit tests); pki_dir:
    the PKI directory (module docstring; '~' expanded, relative paths from the working directory,
    then the repo root); identity: ``role/id`` (None: the node's own, e.g. ``ugv/<robot_id>``); the file
    names are relative to pki_dir (None: ``<role>-<id>.pem`` / ``.key``); mtls: always on (the
    access control keys on the peer's certificate); verify_name_on_connect: the server's
    certificate must name the host connected to (a SAN); close_link_on_expiration: drop links
    whose peer certificate expired.
    """

    enabled: bool = True
    pki_dir: str = DEFAULT_PKI_DIR
    identity: str | None = None
    ca_certificate: str = CA_FILE
    certificate: str | None = None
    private_key: str | None = None
    access_control: str = ACL_FILE
    mtls: Literal[True] = True
    verify_name_on_connect: bool = True
    close_link_on_expiration: bool = True

    @field_validator("identity")
    @classmethod
    def _identity(cls, v: str | None) -> str | None:
        if v is not None:
            Identity.parse(v)
        return v

    @field_validator("pki_dir", "ca_certificate", "certificate", "private_key", "access_control")
    @classmethod
    def _path(cls, v: str | None) -> str | None:
        if v is not None and (not v.strip() or "\x00" in v or len(v) > 4096):
            raise ValueError("expected a file path")
        return v


def resolve_identity(sec: SecurityConfig, default: tuple[str, str] | None) -> Identity:
    if sec.identity is not None:
        return Identity.parse(sec.identity)
    if default is None:
        raise ConfigError("transport.security.identity: no identity given (role/id, e.g. observer/obs1)")
    return Identity(*default)


def _pki_dir(sec: SecurityConfig) -> Path:
    p = Path(sec.pki_dir).expanduser()
    if p.is_dir():
        return p
    if not p.is_absolute() and (REPO_ROOT / p).is_dir():
        return REPO_ROOT / p
    raise ConfigError(f"transport.security.pki_dir: no such directory: {sec.pki_dir} "
                      f"(make one with `copa deploy certs --out {sec.pki_dir} --robots ...`)")


def _file(base: Path, name: str, field_name: str, secret: bool = False) -> Path:
    p = Path(name) if Path(name).is_absolute() else base / name
    if not p.exists():
        raise ConfigError(f"transport.security.{field_name}: no such file: {p}")
    if not p.is_file():
        raise ConfigError(f"transport.security.{field_name}: not a file: {p}")
    if secret and os.name == "posix" and stat.S_IMODE(p.stat().st_mode) & 0o077:
        raise ConfigError(f"transport.security.{field_name}: {p} is readable by others (chmod 600 it)")
    try:
        with open(p, "rb"):
            pass
    except OSError as err:
        raise ConfigError(f"transport.security.{field_name}: cannot read {p}: {err.strerror}") from None
    return p


@dataclass(frozen=True)
class SecurityFiles:
    """The checked files of one identity: the CA, its certificate and key, and the fleet's ACL."""

    identity: Identity
    ca_certificate: Path
    certificate: Path
    private_key: Path
    acl: dict[str, Any] = field(repr=False, hash=False, compare=False, default_factory=dict)


def security_files(sec: SecurityConfig, default_identity: tuple[str, str] | None) -> SecurityFiles:
    """Resolve and check every file ``sec`` names (ConfigError naming the field)."""
    ident = resolve_identity(sec, default_identity)
    base = _pki_dir(sec)
    ca = _file(base, sec.ca_certificate, "ca_certificate")
    cert = _file(base, sec.certificate or f"{ident.stem}.pem", "certificate")
    key = _file(base, sec.private_key or f"{ident.stem}.key", "private_key", secret=True)
    acl_path = _file(base, sec.access_control, "access_control")
    try:
        acl = json.loads(acl_path.read_text(encoding="utf-8"))
    except (ValueError, UnicodeDecodeError) as err:
        raise ConfigError(f"transport.security.access_control: {acl_path} is not JSON: {err}") from None
    return SecurityFiles(ident, ca, cert, key, check_acl(acl, str(acl_path)))


def tls_section(sec: SecurityConfig, files: SecurityFiles) -> dict[str, Any]:
    """Zenoh's ``transport/link/tls`` for these files (the same key and certificate both ways)."""
    return {
        "root_ca_certificate": str(files.ca_certificate.resolve()),
        "listen_private_key": str(files.private_key.resolve()),
        "listen_certificate": str(files.certificate.resolve()),
        "connect_private_key": str(files.private_key.resolve()),
        "connect_certificate": str(files.certificate.resolve()),
        "enable_mtls": True,
        "verify_name_on_connect": sec.verify_name_on_connect,
        "close_link_on_expiration": sec.close_link_on_expiration,
    }


# --------------------------------------------------------------------------------------------
# Endpoints and the effective configuration
# --------------------------------------------------------------------------------------------


def parse_endpoint(ep: str) -> tuple[str, str, int | None]:
    """(protocol, host, port) of ``proto/host:port[#...|?...]`` (host without brackets)."""
    m = _ENDPOINT_RE.match(ep) if isinstance(ep, str) else None
    if not m:
        raise ValueError(f"endpoint {ep!r} must look like tls/<host>:<port>")
    addr = m.group("addr")
    host, sep, port = addr.rpartition(":")
    if not sep:
        raise ValueError(f"endpoint {ep!r}: expected <host>:<port>")
    if not port.isdigit() or not 0 <= int(port) <= 65535:
        raise ValueError(f"endpoint {ep!r}: port must be 0..65535")
    return m.group("proto"), host.strip("[]"), int(port)


def is_loopback_host(host: str) -> bool:
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def is_wildcard_host(host: str) -> bool:
    if host in WILDCARD_HOSTS:
        return True
    try:
        return ipaddress.ip_address(host).is_unspecified
    except ValueError:
        return False


def mode_endpoints(value: Any, mode: str) -> list[str]:
    """Endpoints from a Zenoh ``listen/endpoints`` value: a list, or a dict per mode."""
    if isinstance(value, dict):
        value = value.get(mode) or []
    if value is None:
        return []
    if not isinstance(value, list) or not all(isinstance(e, str) for e in value):
        raise ConfigError(f"zenoh endpoints must be a list of strings, got {value!r}")
    return list(value)


def check_effective(zc: dict[str, Any], *, secure: bool, listen_all_interfaces: bool) -> None:
    """Refuse an unsafe effective Zenoh config (ConfigError naming what is wrong).

    Always: no listener on a wildcard address (0.0.0.0, [::]) unless ``listen_all_interfaces``.
    secure: every endpoint tls/, only tls links, multicast scouting off, mTLS on, access control
    on with default deny. Not secure: every endpoint on loopback.
    """
    mode = zc.get("mode") or "peer"
    listen = mode_endpoints((zc.get("listen") or {}).get("endpoints"), mode)
    connect = mode_endpoints((zc.get("connect") or {}).get("endpoints"), mode)
    for ep in listen:
        _, host, _ = parse_endpoint(ep)
        if is_wildcard_host(host) and not listen_all_interfaces:
            raise ConfigError(f"listen endpoint {ep!r} binds every interface: name the interface's address "
                              "(loopback by default), or set transport.listen_all_interfaces: true")
    if not secure:
        for ep in listen + connect:
            _, host, _ = parse_endpoint(ep)
            if not is_loopback_host(host):
                raise ConfigError(f"endpoint {ep!r}: transport.security.enabled is false, which is allowed "
                                  "only with loopback endpoints (127.0.0.1, ::1, localhost)")
        return
    for ep in listen + connect:
        proto, _, _ = parse_endpoint(ep)
        if proto != "tls":
            raise ConfigError(f"endpoint {ep!r}: with transport.security on, every endpoint is tls/<host>:<port>")
    link = ((zc.get("transport") or {}).get("link") or {})
    if link.get("protocols") != ["tls"]:
        raise ConfigError(f"transport/link/protocols must be ['tls'], got {link.get('protocols')!r}")
    if not (link.get("tls") or {}).get("enable_mtls"):
        raise ConfigError("transport/link/tls/enable_mtls must be true")
    scouting = zc.get("scouting") or {}
    if (scouting.get("multicast") or {}).get("enabled") is not False:
        raise ConfigError("scouting/multicast/enabled must be false with transport.security on")
    check_acl(zc.get("access_control"), "access_control")


# --------------------------------------------------------------------------------------------
# Making the PKI (copa deploy certs)
# --------------------------------------------------------------------------------------------


def _write_private(path: Path, data: bytes) -> None:
    """Write ``data`` to ``path`` readable by its owner only (0600), replacing it."""
    tmp = path.with_name(path.name + ".tmp")
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    try:
        os.fchmod(fd, 0o600)
        os.write(fd, data)
    finally:
        os.close(fd)
    os.replace(tmp, path)


def _write_public(path: Path, data: bytes) -> None:
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_bytes(data)
    os.chmod(tmp, 0o644)
    os.replace(tmp, path)


def _san_names(ident: Identity) -> list:
    from cryptography import x509

    names: list = []
    seen: set[str] = set()
    for h in ("localhost", "127.0.0.1", "::1", ident.id, f"{ident.id}.local", *ident.hosts):
        if h in seen or "_" in h and not _is_ip(h):
            continue  # '_' is not allowed in DNS names
        seen.add(h)
        names.append(x509.IPAddress(ipaddress.ip_address(h)) if _is_ip(h) else x509.DNSName(h))
    return names


def _is_ip(h: str) -> bool:
    try:
        ipaddress.ip_address(h)
        return True
    except ValueError:
        return False


@dataclass
class PKIReport:
    """What ``make_pki`` did: the directory, the fleet, every identity, the ones made now."""

    out_dir: Path
    fleet: str
    identities: list[Identity]
    created: list[Identity]
    ca_created: bool


def make_pki(out_dir: str | Path, fleet: str, identities: Iterable[Identity], *, days: int = 365,
             ca_days: int = 3650, now: datetime.datetime | None = None) -> PKIReport:
    """Make (or extend) a fleet's PKI in ``out_dir`` (module docstring's layout).

    A directory that already holds a CA of this fleet is extended: identities it has are kept,
    new ones are issued by its CA, and ``acl.json`` is rewritten for all of them. Another fleet's
    directory is refused. Private keys are written 0600. ECDSA P-256, SHA-256.
    """
    from cryptography import x509
    from cryptography.hazmat.primitives import hashes, serialization
    from cryptography.hazmat.primitives.asymmetric import ec
    from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID

    check_id(fleet, "fleet")
    if not 1 <= days <= 36500 or not 1 <= ca_days <= 36500:
        raise ValueError("validity must be 1..36500 days")
    out = Path(out_dir)
    if out.exists() and not out.is_dir():
        raise ConfigError(f"--out {out}: exists and is not a directory")
    out.mkdir(parents=True, exist_ok=True)
    os.chmod(out, 0o700)
    now = now or datetime.datetime.now(datetime.timezone.utc)
    start = now - datetime.timedelta(minutes=5)  # clocks slightly apart
    requested = list(identities)
    fleet_path = out / FLEET_FILE
    known: dict[str, Identity] = {}
    ca_created = False
    if fleet_path.exists():
        try:
            data = json.loads(fleet_path.read_text(encoding="utf-8"))
            if data.get("fleet") != fleet:
                raise ConfigError(f"{out} holds the PKI of fleet {data.get('fleet')!r}, not {fleet!r}")
            for d in data.get("identities", []):
                i = Identity(d["role"], d["id"], tuple(d.get("hosts", ())))
                known[i.stem] = i
        except (ValueError, KeyError, TypeError) as err:
            if isinstance(err, ConfigError):
                raise
            raise ConfigError(f"{fleet_path}: unreadable ({err})") from None
    ca_path, ca_key_path = out / CA_FILE, out / CA_KEY_FILE
    if ca_path.exists() != ca_key_path.exists():
        raise ConfigError(f"{out}: {CA_FILE} and {CA_KEY_FILE} must both exist or neither")
    if ca_path.exists():
        ca_cert = x509.load_pem_x509_certificate(ca_path.read_bytes())
        ca_key = serialization.load_pem_private_key(ca_key_path.read_bytes(), password=None)
    else:
        ca_key = ec.generate_private_key(ec.SECP256R1())
        name = x509.Name([x509.NameAttribute(NameOID.ORGANIZATION_NAME, "copa"),
                          x509.NameAttribute(NameOID.COMMON_NAME, f"copa fleet {fleet} CA")])
        ca_cert = (
            x509.CertificateBuilder().subject_name(name).issuer_name(name).public_key(ca_key.public_key())
            .serial_number(x509.random_serial_number()).not_valid_before(start)
            .not_valid_after(now + datetime.timedelta(days=ca_days))
            .add_extension(x509.BasicConstraints(ca=True, path_length=0), critical=True)
            .add_extension(x509.KeyUsage(digital_signature=True, key_cert_sign=True, crl_sign=True,
                                         content_commitment=False, key_encipherment=False, data_encipherment=False,
                                         key_agreement=False, encipher_only=False, decipher_only=False), critical=True)
            .add_extension(x509.SubjectKeyIdentifier.from_public_key(ca_key.public_key()), critical=False)
            .sign(ca_key, hashes.SHA256())
        )
        _write_private(ca_key_path, ca_key.private_bytes(serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8,
                                                         serialization.NoEncryption()))
        _write_public(ca_path, ca_cert.public_bytes(serialization.Encoding.PEM))
        ca_created = True
    created: list[Identity] = []
    for ident in requested:
        if ident.stem in known and (out / f"{ident.stem}.pem").exists():
            continue
        key = ec.generate_private_key(ec.SECP256R1())
        cert = (
            x509.CertificateBuilder()
            .subject_name(x509.Name([x509.NameAttribute(NameOID.ORGANIZATION_NAME, f"copa {fleet}"),
                                     x509.NameAttribute(NameOID.COMMON_NAME, ident.cn)]))
            .issuer_name(ca_cert.subject).public_key(key.public_key()).serial_number(x509.random_serial_number())
            .not_valid_before(start).not_valid_after(now + datetime.timedelta(days=days))
            .add_extension(x509.BasicConstraints(ca=False, path_length=None), critical=True)
            .add_extension(x509.KeyUsage(digital_signature=True, key_cert_sign=False, crl_sign=False,
                                         content_commitment=False, key_encipherment=False, data_encipherment=False,
                                         key_agreement=True, encipher_only=False, decipher_only=False), critical=True)
            .add_extension(x509.ExtendedKeyUsage([ExtendedKeyUsageOID.SERVER_AUTH, ExtendedKeyUsageOID.CLIENT_AUTH]),
                           critical=False)
            .add_extension(x509.SubjectAlternativeName(_san_names(ident)), critical=False)
            .add_extension(x509.AuthorityKeyIdentifier.from_issuer_public_key(ca_key.public_key()), critical=False)
            .sign(ca_key, hashes.SHA256())
        )
        _write_private(out / f"{ident.stem}.key", key.private_bytes(
            serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8, serialization.NoEncryption()))
        _write_public(out / f"{ident.stem}.pem", cert.public_bytes(serialization.Encoding.PEM))
        known[ident.stem] = ident
        created.append(ident)
    everyone = sorted(known.values(), key=lambda i: (i.role, i.id))
    _write_public(fleet_path, (json.dumps({"fleet": fleet, "identities": [
        {"role": i.role, "id": i.id, "cn": i.cn, "hosts": list(i.hosts)} for i in everyone]}, indent=2) + "\n").encode())
    acl = fleet_acl(fleet, everyone)
    _write_public(out / ACL_FILE, (json.dumps(acl, indent=2) + "\n").encode())
    for i in everyone:
        if i.role == "router":
            _write_public(out / f"zenohd-{i.id}.json5", render_json5(
                zenohd_config(fleet, acl, pki_dir=str(out.resolve()), ident=i), f"zenohd {i.cn} of fleet {fleet}"))
    return PKIReport(out, fleet, everyone, created, ca_created)


# --------------------------------------------------------------------------------------------
# Zenoh json5 files (deploy/zenoh/ and zenohd)
# --------------------------------------------------------------------------------------------


def tls_paths(pki_dir: str, ident: Identity) -> dict[str, Any]:
    key, cert = f"{pki_dir}/{ident.stem}.key", f"{pki_dir}/{ident.stem}.pem"
    return {"root_ca_certificate": f"{pki_dir}/{CA_FILE}", "listen_private_key": key, "listen_certificate": cert,
            "connect_private_key": key, "connect_certificate": cert, "enable_mtls": True,
            "verify_name_on_connect": True, "close_link_on_expiration": True}


def agent_config(mode: str, listen: list[str], connect: list[str], acl: dict[str, Any], pki_dir: str,
                 ident: Identity) -> dict[str, Any]:
    """A locked-down Zenoh config of one agent (peer or client)."""
    return {
        "mode": mode,
        "listen": {"endpoints": listen},
        "connect": {"endpoints": connect},
        "scouting": {"multicast": {"enabled": False}, "gossip": {"enabled": True}},
        "transport": {"link": {"protocols": ["tls"], "tls": tls_paths(pki_dir, ident)}},
        "access_control": acl,
    }


def zenohd_config(fleet: str, acl: dict[str, Any], pki_dir: str, ident: Identity,
                  listen: list[str] | None = None) -> dict[str, Any]:
    """A locked-down zenohd (router) config: TLS/mTLS, the fleet's ACL, no multicast, no admin
    space writes; listens on loopback unless told (edit it to the router's address)."""
    cfg = agent_config("router", listen or ["tls/127.0.0.1:7447"], [], acl, pki_dir, ident)
    cfg["adminspace"] = {"enabled": False, "permissions": {"read": False, "write": False}}
    cfg["plugins_loading"] = {"enabled": False}
    return cfg


EXAMPLE_FLEET = "default"
EXAMPLE_IDENTITIES = (Identity("ugv", "ugv1"), Identity("uav", "uav1"), Identity("observer", "gcs1"),
                      Identity("router", "router1"))
"""The fleet the shipped ``deploy/zenoh/*.json5`` are written for (``deploy_zenoh_files``)."""


def deploy_zenoh_files(pki_dir: str = ROBOT_PKI_DIR, fleet: str = EXAMPLE_FLEET,
                       identities: Iterable[Identity] = EXAMPLE_IDENTITIES) -> dict[str, bytes]:
    """The text of ``deploy/zenoh/*.json5`` (a test keeps the shipped files equal to it)."""
    idents = list(identities)
    by_role = {i.role: i for i in idents}
    acl = fleet_acl(fleet, idents)
    ugv, uav, router = by_role["ugv"], by_role["uav"], by_role["router"]
    common_notes = [f"Fleet {fleet!r}: {', '.join(i.cn for i in idents)}. Another fleet: copy the access_control",
                    "section from the acl.json that `copa deploy certs` writes (or let transport.security load it).",
                    "TLS with mutual authentication from the fleet's CA, only tls links, multicast scouting off,",
                    "access control default deny (common/security.py). Listeners bind the addresses named here."]
    return {
        "pair-ugv.json5": render_json5(
            agent_config("peer", ["tls/127.0.0.1:7447"], [], acl, pki_dir, ugv),
            f"UGV {ugv.cn}, pair layout: peer, the UAV connects here.",
            ["Add the UGV's address on the robot link to listen/endpoints, e.g. tls/192.168.10.2:7447", *common_notes]),
        "pair-uav.json5": render_json5(
            agent_config("peer", ["tls/127.0.0.1:7448"], [f"tls/{ugv.id}.local:7447"], acl, pki_dir, uav),
            f"UAV {uav.cn}, pair layout: peer, connects to the UGV.",
            [f"Edit the connect endpoint to the UGV's address (a name or IP in its certificate: "
             f"`copa deploy certs --robots {ugv.role}:{ugv.id}@<ip>`).", *common_notes]),
        "fleet-client.json5": render_json5(
            agent_config("client", [], [f"tls/{router.id}.local:7447"], acl, pki_dir, ugv),
            f"An agent ({ugv.cn} here: change the four tls key/certificate paths per robot) as a client of zenohd.",
            ["Edit the connect endpoint to the router's address (a name or IP in its certificate).", *common_notes]),
        "fleet-router.json5": render_json5(
            zenohd_config(fleet, acl, pki_dir, router),
            f"zenohd {router.cn}: the fleet's router (zenohd -c /etc/copa/zenoh/fleet-router.json5).",
            ["Add the router's address to listen/endpoints, e.g. tls/192.168.10.1:7447. The router",
             "enforces the same access control on every client; admin space and plugins off.", *common_notes]),
    }


def render_json5(cfg: dict[str, Any], title: str, notes: Iterable[str] = ()) -> bytes:
    """JSON (valid json5) with a comment header."""
    head = [f"// {title}", "// Generated by common.security (copa deploy certs); edit addresses, not the rules."]
    head += [f"// {n}" for n in notes]
    return ("\n".join(head) + "\n" + json.dumps(cfg, indent=2) + "\n").encode()
