"""Faults the demo itself injects into a ``LoopbackFlight`` (``DemoFaults``), and the wiring of
the others into the processes (``prepare``: the plan file for ``copa sim vehicle --fault-plan``
and ``copa uav --inject-faults``, the environment that allows the latter, the extra identity and
the foreign PKI of the forged publisher).

- ``ugv-link-loss``: SIGSTOP to the UGV agent's process group at the start, SIGCONT at the end.
  Chosen over a Zenoh-level block because it needs no hook in the transport under test and no
  privileges (no firewall rules), cuts every path at once (the peers form a mesh: blocking one
  link would let gossip route around it), and also exercises the resume: the stopped agent's
  buffered, now old, messages arrive in a burst and must be rejected or skipped, not trusted;
- ``ugv-agent-kill``: SIGKILL to its process group; started again (same arguments, same
  certificate and port) at the end;
- ``forged-publisher``: ``experiments.faults.forge`` in a process of its own, started at the origin
  so that its sessions are up when its window opens (it logs its own start and end).

Times are relative to the origin the demo gives ``start`` (the agent's first estimate in
'follow'); every action is logged with its wall-clock time (``EventLog``).
"""

from __future__ import annotations

import shutil
import signal
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

from common.config import REPO_ROOT
from common.security import Identity, make_pki
from sim.loopback import endpoint
from uav_agent.fault_injection import SIMULATION_ENV, EventLog, FaultSchedule, FaultSpec, write_plan

POLL_S = 0.005
FORGER_IDENTITY = Identity("ugv", "ugv2")  # "another robot" of the fleet


@dataclass
class FaultFiles:
    """Where a run's fault files live (``dir``): the plan, and each injector's event log."""

    dir: Path
    plan: Path = field(init=False)

    def __post_init__(self):
        self.dir.mkdir(parents=True, exist_ok=True)
        self.plan = self.dir / "plan.json"

    @property
    def demo_events(self) -> Path:
        return self.dir / "demo.events.jsonl"

    @property
    def forge_events(self) -> Path:
        return self.dir / "forge.events.jsonl"

    @property
    def foreign_pki(self) -> Path:
        return self.dir / "foreign-pki"

    def event_logs(self) -> list[Path]:
        return sorted(self.dir.glob("*.events.jsonl"))


def prepare(specs: list[FaultSpec], files: FaultFiles) -> dict:
    """The plan file and the LoopbackFlight keyword arguments that wire ``specs`` in."""
    write_plan(files.plan, specs)
    sides = {s.kind.side for s in specs}
    kw: dict = {"extra_vehicle_args": [], "extra_uav_args": [], "uav_env": {}, "extra_identities": ()}
    if "vehicle" in sides:
        kw["extra_vehicle_args"] = ["--fault-plan", str(files.plan)]
    if "uav" in sides:
        kw["extra_uav_args"] = ["--inject-faults", str(files.plan)]
        kw["uav_env"] = {SIMULATION_ENV: "1"}
    if any(s.name == "forged-publisher" for s in specs):
        kw["extra_identities"] = (FORGER_IDENTITY,)
    return kw


class DemoFaults:
    """Runs the demo-side faults of ``specs`` against ``flight`` on a thread of its own."""

    def __init__(self, flight, specs: list[FaultSpec], files: FaultFiles):
        self.flight = flight
        self.files = files
        self.specs = [s for s in specs if s.kind.side == "demo"]
        self.schedule = FaultSchedule([s for s in self.specs if s.name != "forged-publisher"],
                                      EventLog(files.demo_events))
        self.expected_down: set[str] = set()  # processes that may be dead or stopped now
        self.errors: list[str] = []
        self._forgers: list[subprocess.Popen] = []
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._stopped_ugv = False

    def start(self, origin_s: float) -> None:
        self.schedule.start(origin_s)
        for s in self.specs:
            if s.name == "forged-publisher":
                self._start_forger(s, origin_s)
        self._thread = threading.Thread(target=self._run, name="demo-faults", daemon=True)
        self._thread.start()

    def _start_forger(self, s: FaultSpec, origin_s: float) -> None:
        f = self.flight
        shutil.rmtree(self.files.foreign_pki, ignore_errors=True)
        make_pki(self.files.foreign_pki, f.fleet, [Identity("ugv", "ugv1")], days=2)  # another CA, same names
        args = [sys.executable, "-m", "experiments.faults.forge", "--fleet", f.fleet, "--pki", str(f.pki_dir),
                "--foreign-pki", str(self.files.foreign_pki), "--start-wall", f"{origin_s + s.start_s:.3f}",
                "--end-wall", f"{origin_s + s.end_s:.3f}", "--events", str(self.files.forge_events),
                "--start-s", str(s.start_s), "--duration-s", str(s.duration_s)]
        for port in (f.sim_port, f.ugv_port, f.uav_port):
            args += ["--connect", endpoint(port)]
        log = open(f.log_dir / f"forge-{len(self._forgers)}.log", "wb")  # noqa: SIM115 - the process owns it
        self._forgers.append(subprocess.Popen(args, cwd=REPO_ROOT, stdout=log, stderr=subprocess.STDOUT,
                                              env=f.env, start_new_session=True))
        log.close()

    def _run(self) -> None:
        while not self._stop.is_set():
            for spec, ev in self.schedule.update(time.time()):
                try:
                    self._act(spec, ev)
                except Exception as err:  # noqa: BLE001 - a failed injection is reported, not fatal
                    self.errors.append(f"{spec.name} {ev}: {err}")
            if all(st == "done" for st in self.schedule._state):
                return
            self._stop.wait(POLL_S)

    def _act(self, spec: FaultSpec, ev: str) -> None:
        f = self.flight
        if spec.name == "ugv-link-loss":
            if ev == "start":
                self.expected_down.add("ugv")
                self._stopped_ugv = True
                f.signal("ugv", signal.SIGSTOP)
            else:
                f.signal("ugv", signal.SIGCONT)
                self._stopped_ugv = False
                self.expected_down.discard("ugv")
        elif spec.name == "ugv-agent-kill":
            if ev == "start":
                self.expected_down.add("ugv")
                f.signal("ugv", signal.SIGKILL)
                f.procs["ugv"].wait(timeout=5.0)
            else:
                f.restart("ugv")
                self.expected_down.discard("ugv")

    def stop(self) -> None:
        """End the thread; a stopped UGV agent is continued (so that it can be stopped cleanly),
        forgers are stopped."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
        if self._stopped_ugv:
            self.flight.signal("ugv", signal.SIGCONT)
        for p in self._forgers:
            if p.poll() is None:
                p.terminate()
                try:
                    p.wait(timeout=5.0)
                except subprocess.TimeoutExpired:
                    p.kill()
                    p.wait(timeout=5.0)
