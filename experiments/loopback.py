"""The three processes of a loopback flight: ``copa sim vehicle``, ``copa ugv`` and ``copa uav`` on
127.0.0.1 (Zenoh over TLS with mutual authentication and access control from a fresh PKI; MAVLink
over UDP), observed from this process, and scored from the simulator's truth.

``LoopbackFlight`` picks free ports, writes the PKI (``common.security.make_pki``), starts the
three (each in its own session, logs in ``log_dir``), and always stops them (SIGTERM, then SIGKILL
after a bounded wait). ``observe`` collects the truth (``SimUAVTruth``), the agent's estimates
(``UAVStateEstimate``: its reference, phase, mode and timings) and statuses while the agent flies;
``score`` (pure) turns them into the summary ``copa demo`` prints. Used by ``copa demo``, the
loopback integration tests, the fault matrix and ``copa soak``.

For the fault matrix and the soak: ``restart(name)`` starts a stopped or killed process again with
its arguments; ``pid(name)`` / ``pids()`` name the processes (for /proc); the observer also keeps
the UGV agent's statuses and the UAV agent's forecasts; ``keep=False`` stores nothing (a long
run), ``listeners`` get every message as ``listener(kind, msg)`` on the transport's thread.

Priorities: on the robots the agents have computers of their own and run above everything else
there (``deploy/systemd``: the UAV agent at Nice=-10, the UGV agent at -5); here all three share
this machine, so the stand-ins run below the UAV agent by as much (``STAND_IN_NICE``: the simulated
vehicle +10, the UGV agent +5), and a busy simulator delays the agent no more than it would on
the robot. (Raising the niceness needs no privilege; lowering the agent's would.)
"""

from __future__ import annotations

import math
import os
import shutil
import signal
import subprocess
import tempfile
import threading
import time
import uuid
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from common.config import REPO_ROOT
from common.security import Identity, SecurityConfig, make_pki
from common.topics import topic
from common.transport import TransportConfig
from sim.loopback import copa_command, endpoint, free_tcp_port

STOP_TIMEOUT_S = 5.0
STAND_IN_NICE = {"vehicle": 10, "ugv": 5}  # niceness above the UAV agent's (module docstring)
IDENTITIES = (Identity("ugv", "ugv1"), Identity("uav", "uav1"), Identity("sim", "sim1"), Identity("observer", "obs1"))


def free_udp_port() -> int:
    import socket

    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@dataclass
class Observations:
    """What the observer received, in arrival order: truth, estimates, statuses (message objects)."""

    truth: list = field(default_factory=list)
    estimates: list = field(default_factory=list)
    statuses: list = field(default_factory=list)
    ugv_statuses: list = field(default_factory=list)
    forecasts: list = field(default_factory=list)
    lock: threading.Lock = field(default_factory=threading.Lock)
    keep: bool = True
    listeners: list = field(default_factory=list)
    last_estimate: object = None

    def add(self, kind: str, msg) -> None:
        with self.lock:
            if kind == "estimates":
                self.last_estimate = msg
            if self.keep:
                getattr(self, kind).append(msg)
        for listener in self.listeners:
            listener(kind, msg)

    def snapshot(self) -> tuple[list, list, list]:
        with self.lock:
            return list(self.truth), list(self.estimates), list(self.statuses)


class LoopbackFlight:
    """See the module docstring. scenario: the simulator's scenario; uav_config / ugv_config: the
    agents' YAML; rrd_dir: each process writes its Rerun file there (None: no telemetry);
    rerun_connect: stream live to this viewer instead; extra_*_args: more options per process;
    nice: niceness increment per process name (default ``STAND_IN_NICE``; {} runs all at the caller's)."""

    def __init__(self, scenario: str = "scenarios/random.yaml", uav_config: str = "uav.yaml",
                 ugv_config: str = "ugv.yaml", log_dir: str | Path | None = None, fleet: str | None = None,
                 rrd_dir: str | Path | None = None, rerun_connect: str | None = None, seed: int | None = None,
                 extra_vehicle_args: list[str] | None = None, extra_uav_args: list[str] | None = None,
                 extra_ugv_args: list[str] | None = None, env: dict | None = None,
                 extra_identities: tuple[Identity, ...] = (), uav_env: dict | None = None, keep: bool = True,
                 listeners: list | None = None, nice: dict[str, int] | None = None):
        self.scenario, self.uav_config, self.ugv_config = str(scenario), str(uav_config), str(ugv_config)
        self.fleet = fleet or f"d{uuid.uuid4().hex[:10]}"
        self.log_dir = Path(log_dir) if log_dir else Path(tempfile.mkdtemp(prefix="copa-flight-"))
        self.log_dir.mkdir(parents=True, exist_ok=True)
        ports = set()
        while len(ports) < 3:
            ports.add(free_tcp_port())
        self.sim_port, self.ugv_port, self.uav_port = sorted(ports)
        self.mavlink_port = free_udp_port()
        self.pki_dir = self.log_dir / "pki"
        self.rrd_dir = Path(rrd_dir) if rrd_dir else None
        self.rerun_connect = rerun_connect
        self.seed = seed
        self.extra = {"vehicle": extra_vehicle_args or [], "uav": extra_uav_args or [], "ugv": extra_ugv_args or []}
        self.env = dict(os.environ, PYTHONUNBUFFERED="1", **(env or {}))
        self.uav_env = dict(uav_env or {})
        self.identities = tuple(IDENTITIES) + tuple(extra_identities)
        self.nice = dict(STAND_IN_NICE if nice is None else nice)
        self.args: dict[str, list[str]] = {}
        self.procs: dict[str, subprocess.Popen] = {}
        self.returncodes: dict[str, int | None] = {}
        self._logs: list = []
        self.obs = Observations(keep=keep, listeners=list(listeners or []))
        self._transport = None

    # ------------------------------------------------------------------ processes

    def _common(self, name: str) -> list[str]:
        out = ["--fleet", self.fleet, "--pki", str(self.pki_dir)]
        if self.rerun_connect:
            out += ["--rerun-connect", self.rerun_connect]
        elif self.rrd_dir is not None:
            out += ["--rrd", str(self.rrd_dir / f"{name}.rrd")]
        return out

    def _spawn(self, name: str, args: list[str]) -> subprocess.Popen:
        out = open(self.log_dir / f"{name}.log", "ab")  # noqa: SIM115 - closed in stop()
        self._logs.append(out)
        env = dict(self.env, **self.uav_env) if name == "uav" else self.env
        nice = self.nice.get(name, 0)
        prefix = ["nice", "-n", str(nice)] if nice and shutil.which("nice") else []
        proc = subprocess.Popen(prefix + copa_command() + args, cwd=REPO_ROOT, stdout=out, stderr=subprocess.STDOUT,
                                env=env, start_new_session=True)
        self.procs[name] = proc
        self.args[name] = list(args)
        return proc

    def restart(self, name: str) -> subprocess.Popen:
        """Start ``name`` again with the arguments it had (the old process must be gone: killed
        or exited; it is reaped first)."""
        old = self.procs.get(name)
        if old is not None:
            if old.poll() is None:
                raise RuntimeError(f"{name} is still running")
            old.wait()
        return self._spawn(name, self.args[name])

    def pid(self, name: str) -> int | None:
        p = self.procs.get(name)
        return p.pid if p is not None and p.poll() is None else None

    def pids(self) -> dict[str, int]:
        return {n: p.pid for n, p in self.procs.items() if p.poll() is None}

    def start(self) -> "LoopbackFlight":
        make_pki(self.pki_dir, self.fleet, list(self.identities), days=2)
        if self.rrd_dir is not None:
            self.rrd_dir.mkdir(parents=True, exist_ok=True)
        seed = ["--seed", str(self.seed)] if self.seed is not None else []
        self._spawn("vehicle", ["sim", "vehicle", "--scenario", self.scenario, "--ugv-start", "offboard",
                                "--mavlink-out", f"127.0.0.1:{self.mavlink_port}", "--mavlink-listen", "127.0.0.1:0",
                                "--listen", endpoint(self.sim_port), *seed, *self._common("sim"),
                                *self.extra["vehicle"]])
        self._spawn("ugv", ["ugv", "--config", self.ugv_config, "--listen", endpoint(self.ugv_port),
                            "--connect", endpoint(self.sim_port), *self._common("ugv"), *self.extra["ugv"]])
        self._spawn("uav", ["uav", "--config", self.uav_config, "--mavlink", f"udpin:127.0.0.1:{self.mavlink_port}",
                            "--listen", endpoint(self.uav_port), "--connect", endpoint(self.sim_port),
                            "--connect", endpoint(self.ugv_port), *self._common("uav"), *self.extra["uav"]])
        self._observe()
        return self

    def _observe(self) -> None:
        from common.transport import open_transport

        cfg = TransportConfig(fleet=self.fleet, connect=[endpoint(p) for p in (self.sim_port, self.ugv_port,
                                                                                self.uav_port)],
                              security=SecurityConfig(pki_dir=str(self.pki_dir), identity="observer/obs1"))
        self._transport = t = open_transport(cfg)
        t.subscribe(topic("sim_uav_truth"), "uav1", on_message=lambda m: self.obs.add("truth", m))
        t.subscribe(topic("uav_estimate"), "uav1", on_message=lambda m: self.obs.add("estimates", m))
        t.subscribe(topic("uav_status"), "uav1", on_message=lambda m: self.obs.add("statuses", m))
        t.subscribe(topic("ugv_status"), "ugv1", on_message=lambda m: self.obs.add("ugv_statuses", m))
        t.subscribe(topic("uav_forecast"), "uav1", on_message=lambda m: self.obs.add("forecasts", m))

    def alive(self, name: str) -> bool:
        p = self.procs.get(name)
        return p is not None and p.poll() is None

    def phase(self) -> str:
        est = self.obs.last_estimate
        return est.phase if est is not None else ""

    def wait_phase(self, phase: str, timeout_s: float, stop: threading.Event | None = None) -> bool:
        """Block until the agent reports ``phase`` (or any process died, or the timeout)."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if self.phase() == phase:
                return True
            if not all(self.alive(n) for n in self.procs) or (stop is not None and stop.is_set()):
                return False
            time.sleep(0.05)
        return False

    def signal(self, name: str, sig: int = signal.SIGTERM) -> None:
        p = self.procs.get(name)
        if p is not None and p.poll() is None:
            os.killpg(p.pid, sig)

    def stop_process(self, name: str, timeout_s: float = STOP_TIMEOUT_S) -> int | None:
        """SIGTERM one process, wait (bounded), SIGKILL if it lingers; its return code."""
        p = self.procs.get(name)
        if p is None:
            return None
        if p.poll() is None:
            try:
                p.send_signal(signal.SIGTERM)
                p.wait(timeout=timeout_s)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait(timeout=timeout_s)
        self.returncodes[name] = p.returncode
        return p.returncode

    def stop(self) -> dict[str, int | None]:
        """Stop the agent first (it sends its land command), then the UGV agent and the simulator."""
        for name in ("uav", "ugv", "vehicle"):
            if name in self.procs:
                self.stop_process(name)
        if self._transport is not None:
            self._transport.close()
            self._transport = None
        for f in self._logs:
            f.close()
        self._logs.clear()
        shutil.rmtree(self.pki_dir, ignore_errors=True)
        return dict(self.returncodes)

    def log(self, name: str) -> str:
        p = self.log_dir / f"{name}.log"
        return p.read_text(errors="replace") if p.exists() else ""

    def __enter__(self) -> "LoopbackFlight":
        try:
            return self.start()
        except BaseException:
            self.stop()
            raise

    def __exit__(self, *exc) -> None:
        self.stop()


# ---------------------------------------------------------------------- scoring


def _pct(values, q) -> float:
    a = np.asarray([v for v in values if v is not None and math.isfinite(v)], dtype=float)
    return float(np.percentile(a, q)) if a.size else float("nan")


def score(truth: list, estimates: list, out_of_range_m: float = 5.0, min_height_m: float = 0.1) -> dict:
    """The flight's figures over its follow phase (the agent's estimates say when it followed):
    rmse_m of the true relative position against the agent's reference (interpolated at the
    truth's stamps); visibility_rate and median_image_distance_px from the truth's projection;
    setpoint_max_gap_ms from the vehicle's record of OFFBOARD setpoints; mpc_step_ms, loop_ms and
    tag_detect_ms {p50, p99} from the agent; status 'ok' or why the flight failed."""
    follow = [e for e in estimates if e.phase == "follow"]
    out: dict = {"follow_samples": len(follow), "truth_samples": 0}
    if len(follow) < 2:
        return {**out, "status": "failed: the agent never followed", "duration_s": 0.0}
    t0, t1 = follow[0].stamp_s, follow[-1].stamp_s
    tr = [m for m in truth if t0 <= m.stamp_s <= t1]
    out["truth_samples"] = len(tr)
    if len(tr) < 2:
        return {**out, "status": "failed: no truth while following", "duration_s": t1 - t0}
    te = np.array([e.stamp_s for e in follow])
    p_ref = np.array([e.p_ref for e in follow])
    tt = np.array([m.stamp_s for m in tr])
    ref = np.stack([np.interp(tt, te, p_ref[:, i]) for i in range(3)], axis=1)
    p = np.array([m.p_B_in_N for m in tr])
    err = np.linalg.norm(p - ref, axis=1)
    vis = np.array([m.visible for m in tr])
    d = np.array([math.hypot(m.u_I, m.v_I) for m in tr if m.visible and m.u_I is not None])
    horiz = np.array([m.horizontal_distance_m for m in tr])
    height = np.array([m.p_B_in_W[2] for m in tr])
    gaps = [m.offboard_setpoint_gap_max_s for m in tr]
    out.update({
        "duration_s": float(t1 - t0),
        "rmse_m": float(np.sqrt(np.mean(err ** 2))),
        "max_error_m": float(err.max()),
        "visibility_rate": float(vis.mean()),
        "median_image_distance_px": float(np.median(d)) if d.size else float("nan"),
        "mean_image_distance_px": float(d.mean()) if d.size else float("nan"),
        "setpoint_max_gap_ms": float(1e3 * max(gaps)) if gaps else float("nan"),
        "mpc_step_ms": {"p50": _pct([e.mpc_ms for e in follow], 50), "p99": _pct([e.mpc_ms for e in follow], 99)},
        "loop_ms": {"p50": _pct([e.loop_ms for e in follow], 50), "p99": _pct([e.loop_ms for e in follow], 99)},
        "tag_detect_ms": {"p50": _pct([e.detect_ms for e in follow], 50),
                          "p99": _pct([e.detect_ms for e in follow], 99)},
        "modes": sorted({e.mode for e in follow}),
        "max_horizontal_distance_m": float(horiz.max()),
        "min_height_m": float(height.min()),
    })
    if horiz.max() > out_of_range_m:
        out["status"] = f"failed: out of range ({horiz.max():.1f} m > {out_of_range_m:g} m)"
    elif height.min() < min_height_m:
        out["status"] = f"failed: crashed (height {height.min():.2f} m)"
    else:
        out["status"] = "ok"
    return out
