"""Fault injection for loopback runs (``copa demo --fault``): development only, never on a robot.

The fault catalogue (``FAULTS``), the plan file the demo writes (``FaultPlan``, JSON), the
schedule each injecting process runs (``FaultSchedule``: times relative to a shared origin, the
vehicle's first OFFBOARD entry / the agent's FOLLOW phase, which happen within a few tens of ms of
each other) and the log of what was actually injected when (``EventLog``: JSON lines of wall-clock
times, the ground truth the demo scores detection against).

Where each fault is injected (``FaultKind.side``):

- ``demo`` (experiments.faults): signals to the UGV agent's process group, a forged publisher;
- ``vehicle`` (``copa sim vehicle --fault-plan FILE``, ``sim.vehicle.faults``): camera, gimbal,
  MAVLink;
- ``uav`` (``copa uav --inject-faults FILE``, ``UAVFaultInjector`` here): the MPC's QP solution made
  non-finite, the control loop blocked. Refused unless the environment says this is a simulation
  (``COPA_SIMULATION=1``) and the MAVLink link is UDP on loopback (a robot's is a serial port):
  the robot can never run it by accident (``injection_refused``).

Pure apart from ``EventLog`` (a file) and ``UAVFaultInjector`` (the agent's objects).
"""

from __future__ import annotations

import json
import math
import os
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Literal

from pydantic import Field

from common.config import ConfigError, StrictModel, parse_config

SIMULATION_ENV = "COPA_SIMULATION"
"""Environment variable that must be ``1`` for ``copa uav --inject-faults``."""
DEFAULT_START_S = 5.0
"""Default start of a fault (s after the follow phase began)."""
ATTITUDE_DELAY_S = 0.2
"""How late ``attitude-delayed`` delivers the vehicle's ATTITUDE / ATTITUDE_QUATERNION (s)."""
MAX_START_S = 86400.0
MAX_DURATION_S = 3600.0
PLAN_VERSION = 1


@dataclass(frozen=True)
class FaultKind:
    """One fault of the matrix: where it is injected, its default duration (s), the agent's
    detection signal (a reason code of its status notes, ``uav_agent.supervisor``; None: nothing
    for the agent to detect, the transport refuses it), whether the flight is expected to go on
    afterwards (``transient``), and what it does."""

    name: str
    side: Literal["demo", "vehicle", "uav"]
    default_duration_s: float
    signal: str | None
    transient: bool
    description: str


FAULTS: dict[str, FaultKind] = {k.name: k for k in (
    FaultKind("ugv-link-loss", "demo", 1.0, "ugv_stale", True,
              "the UGV agent's process group stopped (SIGSTOP) and continued (SIGCONT): no UGV motion reaches the UAV"),
    FaultKind("ugv-agent-kill", "demo", 1.0, "ugv_stale", True,
              "the UGV agent killed (SIGKILL) and started again after the duration"),
    FaultKind("camera-freeze", "vehicle", 1.0, "camera_frozen", True,
              "the camera keeps sending the last image (new stamps and sequence numbers, the same pixels)"),
    FaultKind("camera-drop", "vehicle", 1.0, "camera_silent", True, "no camera frames"),
    FaultKind("tag-garbage", "vehicle", 1.0, "tag_missing", True,
              "frames whose content is scrambled (16 px blocks shuffled): the tags are noise"),
    FaultKind("gimbal-stuck", "vehicle", 1.5, "gimbal_stuck", True, "the simulated gimbal ignores commands"),
    FaultKind("attitude-delayed", "vehicle", 2.0, "attitude_delayed", True,
              f"ATTITUDE / ATTITUDE_QUATERNION delivered {ATTITUDE_DELAY_S:g} s late"),
    FaultKind("fc-link-loss", "vehicle", 2.0, "autopilot_silent", False,
              "no MAVLink either way; the vehicle's offboard-loss failsafe (COM_OF_LOSS_T, COM_OBL_RC_ACT) acts"),
    FaultKind("mpc-nan", "uav", 0.3, "mpc_fallback", True, "the MPC's QP solution becomes non-finite"),
    FaultKind("uav-loop-stall", "uav", 0.3, "loop_stall", True, "the agent's control loop blocks"),
    FaultKind("forged-publisher", "demo", 2.0, None, True,
              "a foreign-CA certificate and another robot's certificate publish UGV motion and UAV land commands"),
)}
GAP_ALLOWED = frozenset({"fc-link-loss", "uav-loop-stall"})
"""Faults under which the setpoint stream may gap more than 100 ms."""
FaultName = Literal[tuple(FAULTS)]  # type: ignore[valid-type]


@dataclass(frozen=True)
class FaultSpec:
    """One injection: ``name`` from ``start_s`` for ``duration_s`` (s, after the origin)."""

    name: str
    start_s: float
    duration_s: float

    @property
    def end_s(self) -> float:
        return self.start_s + self.duration_s

    @property
    def kind(self) -> FaultKind:
        return FAULTS[self.name]


def parse_fault(text: str) -> FaultSpec:
    """``NAME[:START_S[:DURATION_S]]`` (defaults: ``DEFAULT_START_S``, the fault's own duration);
    ValueError with one line naming what is wrong."""
    parts = str(text).split(":")
    name = parts[0]
    if name not in FAULTS:
        raise ValueError(f"unknown fault {name!r}: expected one of {', '.join(FAULTS)}")
    if len(parts) > 3:
        raise ValueError(f"{text!r}: expected NAME[:START_S[:DURATION_S]]")

    def number(s: str, what: str, lo: float, hi: float, lo_open: bool) -> float:
        try:
            v = float(s)
        except ValueError:
            raise ValueError(f"{text!r}: {what} must be a number, got {s!r}") from None
        if not math.isfinite(v) or v < lo or (lo_open and v == lo) or v > hi:
            raise ValueError(f"{text!r}: {what} must be in {'(' if lo_open else '['}{lo:g}, {hi:g}], got {s!r}")
        return v

    start = number(parts[1], "START_S", 0.0, MAX_START_S, False) if len(parts) > 1 and parts[1] else DEFAULT_START_S
    dur = (number(parts[2], "DURATION_S", 0.0, MAX_DURATION_S, True) if len(parts) > 2 and parts[2]
           else FAULTS[name].default_duration_s)
    return FaultSpec(name, start, dur)


class FaultEntry(StrictModel):
    name: FaultName
    start_s: float = Field(ge=0.0, le=MAX_START_S, description="s after the origin")
    duration_s: float = Field(gt=0.0, le=MAX_DURATION_S, description="s")


class FaultPlan(StrictModel):
    """The plan file: ``{"version": 1, "faults": [{"name", "start_s", "duration_s"}, ...]}``."""

    version: Literal[1] = PLAN_VERSION
    faults: list[FaultEntry] = Field(default_factory=list, max_length=1000)

    def specs(self, side: str | None = None) -> list[FaultSpec]:
        out = [FaultSpec(f.name, f.start_s, f.duration_s) for f in self.faults]
        return [s for s in out if side is None or s.kind.side == side]


def plan_of(specs: list[FaultSpec]) -> FaultPlan:
    return FaultPlan(faults=[FaultEntry(name=s.name, start_s=s.start_s, duration_s=s.duration_s) for s in specs])


def write_plan(path: str | Path, specs: list[FaultSpec]) -> Path:
    p = Path(path)
    p.write_text(plan_of(specs).model_dump_json(indent=2) + "\n")
    return p


def load_plan(path: str | Path) -> FaultPlan:
    """The plan in ``path`` (ConfigError naming the file and the field)."""
    p = Path(path)
    try:
        data = json.loads(p.read_text(encoding="utf-8"))
    except OSError as err:
        raise ConfigError(f"fault plan {p}: {err.strerror or err}") from None
    except (ValueError, UnicodeDecodeError) as err:
        raise ConfigError(f"fault plan {p}: not JSON ({err})") from None
    return parse_config(data, FaultPlan, f"fault plan {p}")


def events_path(plan_path: str | Path) -> Path:
    """Where the process given ``plan_path`` logs its injections: ``<plan>.events.jsonl``."""
    p = Path(plan_path)
    return p.with_name(p.stem + ".events.jsonl")


class EventLog:
    """Append-only JSON lines ``{"name", "event": "start"|"end"|..., "wall_s", ...}`` (flushed at
    once: the demo reads them while the process may be killed)."""

    def __init__(self, path: str | Path | None):
        self.path = Path(path) if path is not None else None
        self._lock = threading.Lock()

    def write(self, name: str, event: str, wall_s: float, **extra) -> None:
        if self.path is None:
            return
        line = json.dumps({"name": name, "event": event, "wall_s": float(wall_s), **extra})
        with self._lock, open(self.path, "a", encoding="utf-8") as f:
            f.write(line + "\n")


def read_events(path: str | Path) -> list[dict]:
    """The events of a log (missing file: none; a torn last line is skipped)."""
    p = Path(path)
    if not p.exists():
        return []
    out = []
    for line in p.read_text(encoding="utf-8").splitlines():
        try:
            ev = json.loads(line)
        except ValueError:
            continue
        if isinstance(ev, dict) and "name" in ev and "event" in ev and "wall_s" in ev:
            out.append(ev)
    return out


class FaultSchedule:
    """The faults of one process on its clock: ``start(origin_s)`` anchors them (wall s, first
    call wins), ``update(now)`` starts and ends them (each transition logged once), ``active(name)``
    says whether one is on now. Thread-safe."""

    def __init__(self, specs: list[FaultSpec], log: EventLog | None = None):
        self.specs = list(specs)
        self.log = log or EventLog(None)
        self.origin_s: float | None = None
        self._state = ["pending"] * len(self.specs)  # pending -> active -> done
        self._lock = threading.Lock()

    def start(self, origin_s: float) -> None:
        with self._lock:
            if self.origin_s is None:
                self.origin_s = float(origin_s)
                self.log.write("origin", "origin", origin_s)

    def names(self) -> set[str]:
        return {s.name for s in self.specs}

    def update(self, now_s: float) -> list[tuple[FaultSpec, str]]:
        """Transitions at ``now_s``: [(spec, 'start' | 'end')], in order."""
        out: list[tuple[FaultSpec, str]] = []
        with self._lock:
            if self.origin_s is None:
                return out
            t = now_s - self.origin_s
            for i, s in enumerate(self.specs):
                if self._state[i] == "pending" and t >= s.start_s:
                    self._state[i] = "active"
                    out.append((s, "start"))
                if self._state[i] == "active" and t >= s.end_s:
                    self._state[i] = "done"
                    out.append((s, "end"))
        for s, ev in out:
            self.log.write(s.name, ev, now_s, start_s=s.start_s, duration_s=s.duration_s)
        return out

    def active(self, name: str) -> bool:
        with self._lock:
            return any(st == "active" and s.name == name for s, st in zip(self.specs, self._state))

    def due(self, name: str, now_s: float) -> FaultSpec | None:
        """A pending fault of ``name`` whose start has come (not marked: see ``mark``)."""
        with self._lock:
            if self.origin_s is None:
                return None
            for s, st in zip(self.specs, self._state):
                if s.name == name and st == "pending" and now_s - self.origin_s >= s.start_s:
                    return s
        return None

    def mark(self, spec: FaultSpec, state: str, now_s: float) -> None:
        """Set one fault's state by hand (a fault that blocks its own thread logs both ends)."""
        with self._lock:
            i = self.specs.index(spec)
            self._state[i] = "active" if state == "start" else "done"
        self.log.write(spec.name, state, now_s, start_s=spec.start_s, duration_s=spec.duration_s)


# ------------------------------------------------------------------------------------ the agent side


def injection_refused(env: dict | None, link_connection: str) -> str | None:
    """Why ``copa uav --inject-faults`` must not run here (None: it may): the environment must set
    ``COPA_SIMULATION=1`` and the MAVLink connection must be UDP on loopback."""
    env = os.environ if env is None else env
    if env.get(SIMULATION_ENV) != "1":
        return f"--inject-faults is for simulations only: set {SIMULATION_ENV}=1 (never on a robot)"
    scheme, _, rest = str(link_connection).partition(":")
    host = rest.split(":")[0]
    if scheme not in ("udpin", "udpout", "udp") or host not in ("127.0.0.1", "localhost"):
        return f"--inject-faults needs a simulated autopilot on loopback UDP, not {link_connection!r}"
    return None


def _nan_while(broken: Callable[[], bool]):
    """A QP result filter (``OSQPQP.set_result_filter``): while ``broken()`` every primal value is
    NaN, what a numerically broken QP returns; otherwise the result as it was."""
    import dataclasses

    import numpy as np

    def apply(r):
        return dataclasses.replace(r, x=np.full_like(np.asarray(r.x, dtype=float), np.nan)) if broken() else r

    return apply


class UAVFaultInjector:
    """The agent-side faults of a plan (``mpc-nan``, ``uav-loop-stall``). ``install(controller)``
    puts the QP-solution fault in (the MPC itself must then detect the non-finite solution and fall
    back); ``before_step(now)``, called at the top of each control cycle, updates the schedule
    and blocks the cycle for a ``uav-loop-stall``. The origin is set by ``start(t)`` (FOLLOW)."""

    def __init__(self, plan: FaultPlan, log: EventLog, sleep: Callable[[float], None] = time.sleep):
        self.schedule = FaultSchedule(plan.specs("uav"), log)
        self._sleep = sleep
        self.installed: list[str] = []

    def start(self, origin_s: float) -> None:
        self.schedule.start(origin_s)

    def install(self, controller) -> None:
        if "mpc-nan" in self.schedule.names():
            qp = getattr(getattr(controller, "solver", None), "qp", None)  # MPCSolver's OSQPQP
            if qp is None or not hasattr(qp, "set_result_filter"):
                raise ValueError("fault mpc-nan needs an MPC controller")
            qp.set_result_filter(_nan_while(lambda: self.schedule.active("mpc-nan")))
            self.installed.append("mpc-nan")

    def before_step(self, now_s: float, clock: Callable[[], float] = time.time) -> None:
        spec = self.schedule.due("uav-loop-stall", now_s)
        if spec is not None:
            self.schedule.mark(spec, "start", clock())
            self._sleep(spec.duration_s)
            self.schedule.mark(spec, "end", clock())
        self.schedule.update(now_s)


__all__ = ["FAULTS", "FaultKind", "FaultSpec", "FaultPlan", "FaultSchedule", "EventLog", "UAVFaultInjector",
           "parse_fault", "load_plan", "write_plan", "read_events", "events_path", "injection_refused",
           "GAP_ALLOWED", "ATTITUDE_DELAY_S", "DEFAULT_START_S", "SIMULATION_ENV"]
