"""Run ``copa sim ugv`` + ``copa ugv`` as separate processes on 127.0.0.1 (tests, benchmark).

``LoopbackUGV`` makes a fleet PKI in a temporary directory (``common.security.make_pki``: a CA,
the identities ``ugv/<robot>``, ``sim/sim1``, ``observer/obs1`` and any ``extra_identities``, the
fleet's access control), picks free TCP ports at run time, starts the UGV agent (listening on one
port, connecting to the simulator's) and the simulated UGV (listening on the other; it holds
simulated time at 0 until the agent subscribes, so runs are deterministic in simulated time), both
with TLS, mutual authentication and access control on, and always stops both (SIGTERM, then
SIGKILL after a bounded wait). Observers connect to ``endpoints`` with ``observer_config()`` (any
identity of the PKI). Multicast scouting is off; only explicit loopback endpoints are used.
"""

from __future__ import annotations

import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
import uuid
from pathlib import Path

from common.config import REPO_ROOT
from common.security import Identity, SecurityConfig, make_pki
from common.transport import TransportConfig

STOP_TIMEOUT_S = 5.0  # SIGTERM -> SIGKILL
WAIT_SUBSCRIBER_S = 20.0  # the simulator holds t_sim = 0 until the agent has subscribed
LOOPBACK = "127.0.0.1"


def free_tcp_port() -> int:
    """A TCP port on 127.0.0.1 that was free a moment ago (bind to port 0)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind((LOOPBACK, 0))
        return s.getsockname()[1]


def endpoint(port: int, proto: str = "tls") -> str:
    """A loopback Zenoh endpoint (TLS by default: every COPA session is)."""
    return f"{proto}/{LOOPBACK}:{port}"


SIM_IDENTITY = Identity("sim", "sim1")
OBSERVER_IDENTITY = Identity("observer", "obs1")


def make_test_pki(pki_dir: str | Path, fleet: str, robot_id: str = "ugv1",
                  extra: list[Identity] | tuple[Identity, ...] = ()) -> Path:
    """A fleet PKI for a loopback run: ugv/<robot_id>, sim/sim1, observer/obs1 and ``extra``."""
    make_pki(pki_dir, fleet, [Identity("ugv", robot_id), SIM_IDENTITY, OBSERVER_IDENTITY, *extra], days=2)
    return Path(pki_dir)


def secure_config(fleet: str, pki_dir: str | Path, identity: Identity | str, listen: list[str] | None = None,
                  connect: list[str] | None = None) -> TransportConfig:
    """TransportConfig of a test process with ``identity``'s certificate from ``pki_dir``."""
    ident = identity if isinstance(identity, Identity) else Identity.parse(identity)
    return TransportConfig(fleet=fleet, mode="peer", listen=listen or [], connect=connect or [],
                           security=SecurityConfig(pki_dir=str(pki_dir), identity=ident.cn))


def copa_command() -> list[str]:
    """How to run ``copa`` from this interpreter (no reliance on PATH)."""
    return [sys.executable, "-m", "experiments.cli"]


class LoopbackUGV:
    """Context manager: simulated UGV + UGV agent processes on loopback.

    scenario: scenario YAML for ``copa sim ugv``; agent_config: YAML for ``copa ugv``;
    duration_s: wall-clock life of both (bounds a forgotten run); log files land in ``log_dir``.
    """

    def __init__(
        self,
        scenario: str | Path = "scenarios/random.yaml",
        agent_config: str | Path = "ugv.yaml",
        duration_s: float = 60.0,
        fleet: str | None = None,
        robot_id: str = "ugv1",
        log_dir: str | Path | None = None,
        extra_sim_args: list[str] | None = None,
        extra_identities: list[Identity] | tuple[Identity, ...] = (),
    ):
        self.scenario = str(scenario)
        self.agent_config = str(agent_config)
        self.duration_s = duration_s
        self.fleet = fleet or f"t{uuid.uuid4().hex[:10]}"
        self.robot_id = robot_id
        self.sim_port = free_tcp_port()
        self.agent_port = free_tcp_port()
        while self.agent_port == self.sim_port:
            self.agent_port = free_tcp_port()
        self.log_dir = Path(log_dir) if log_dir else Path(tempfile.mkdtemp(prefix="copa-loopback-"))
        self.pki_dir = make_test_pki(self.log_dir / "pki", self.fleet, robot_id, extra_identities)
        self.extra_sim_args = extra_sim_args or []
        self.sim: subprocess.Popen | None = None
        self.agent: subprocess.Popen | None = None
        self._logs: list = []

    @property
    def endpoints(self) -> list[str]:
        return [endpoint(self.sim_port), endpoint(self.agent_port)]

    def observer_config(self, identity: Identity | str = OBSERVER_IDENTITY) -> TransportConfig:
        """Transport config of a third process connecting to both, as ``identity`` (one of the
        PKI's: observer/obs1 by default; sim/sim1 may publish encoder ticks)."""
        return secure_config(self.fleet, self.pki_dir, identity, connect=self.endpoints)

    def _spawn(self, name: str, args: list[str]) -> subprocess.Popen:
        out = open(self.log_dir / f"{name}.log", "wb")  # noqa: SIM115 - closed in stop()
        self._logs.append(out)
        env = dict(os.environ, PYTHONUNBUFFERED="1")
        return subprocess.Popen(copa_command() + args, cwd=REPO_ROOT, stdout=out, stderr=subprocess.STDOUT,
                                env=env, start_new_session=True)

    def start_sim(self) -> None:
        self.sim = self._spawn("sim", [
            "sim", "ugv", "--scenario", self.scenario, "--robot-id", self.robot_id, "--fleet", self.fleet,
            "--listen", endpoint(self.sim_port), "--pki", str(self.pki_dir), "--duration", str(self.duration_s),
            "--wait-subscriber", str(WAIT_SUBSCRIBER_S), *self.extra_sim_args,
        ])

    def start_agent(self) -> None:
        self.agent = self._spawn("agent", [
            "ugv", "--config", self.agent_config, "--robot-id", self.robot_id, "--fleet", self.fleet,
            "--listen", endpoint(self.agent_port), "--connect", endpoint(self.sim_port), "--pki", str(self.pki_dir),
            "--duration", str(self.duration_s),
        ])

    def start(self) -> "LoopbackUGV":
        self.start_agent()
        self.start_sim()
        return self

    def log(self, name: str) -> str:
        p = self.log_dir / f"{name}.log"
        return p.read_text(errors="replace") if p.exists() else ""

    @staticmethod
    def kill(proc: subprocess.Popen | None, sig: int = signal.SIGTERM, timeout_s: float = STOP_TIMEOUT_S) -> int | None:
        """Signal one process we started, wait (bounded), SIGKILL if it lingers; its return code."""
        if proc is None:
            return None
        if proc.poll() is None:
            try:
                proc.send_signal(sig)
                proc.wait(timeout=timeout_s)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait(timeout=timeout_s)
            except ProcessLookupError:
                pass
        return proc.returncode

    def stop(self) -> None:
        """Stop both processes; the run's PKI (its private keys) goes with them, the logs stay."""
        for p in (self.agent, self.sim):
            self.kill(p)
        for f in self._logs:
            f.close()
        self._logs.clear()
        shutil.rmtree(self.pki_dir, ignore_errors=True)

    def __enter__(self) -> "LoopbackUGV":
        try:
            return self.start()
        except BaseException:
            self.stop()
            raise

    def __exit__(self, *exc) -> None:
        self.stop()


def wait_until(predicate, timeout_s: float, poll_s: float = 0.02) -> bool:
    """Poll ``predicate()`` until true or ``timeout_s`` (s) passes."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(poll_s)
    return bool(predicate())
