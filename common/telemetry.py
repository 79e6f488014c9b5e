"""Telemetry to Rerun (rerun-sdk 0.41), shared by the UAV agent, the UGV agent and the simulator.

Each process makes one ``Telemetry`` from a ``TelemetryConfig`` (YAML section ``telemetry:`` or
the CLI options of ``add_cli_arguments``) and hands it to its own logger (``uav_agent.telemetry``,
``ugv_agent.telemetry``, ``sim.telemetry``). Where the data goes:

- ``--rerun-connect URL``: stream to a viewer or server, e.g. one started with
  ``rerun --serve-grpc --bind 127.0.0.1 --port 9876`` (URL ``rerun+http://127.0.0.1:9876/proxy``)
  or a native viewer ``rerun --bind 127.0.0.1``. The SDK only connects out; nothing listens.
- ``--rrd FILE``: write an .rrd file (both may be given).
- ``--rerun-spawn``: start a native viewer bound to 127.0.0.1 on a free port and stream to it
  (needs a display). Nothing here ever serves on 0.0.0.0: ``rr.serve_grpc`` and
  ``rr.serve_web_viewer`` (which bind all interfaces) are never called.
- none of them: telemetry is disabled; every call returns at once (~0.1 us) and rerun is not
  even imported.

One recording across processes: the application id (``copa``) and the recording id are shared.
The recording id comes from ``--rerun-recording-id`` / the config, else the environment variable
``COPA_RERUN_RECORDING_ID``, else a random one (then each process makes its own recording).
``session_env()`` makes the variables a launcher passes to the processes it starts.

Time line: ``t`` (a duration, s) = ``stamp_s - time_origin_s``, where ``stamp_s`` is the stamp
the caller passes with each call: the pipeline's clock — the simulated time in an in-process
simulation, the wall clock ``time.time()`` (the clock of the Zenoh message stamps and of
``CameraFrame.stamp_s``) in the agents and the real-time simulator, so the three processes
line up. ``time_origin_s`` comes from ``--rerun-time-origin`` / the config, else
``COPA_RERUN_TIME_ORIGIN_S``, else the first stamp this process logs (set it for several
processes, as ``session_env()`` does). Rerun also records its own ``log_time`` (wall clock).

Never stalling a control loop: a call checks the stream's rate limit (``RateLimits``, on the
stamps), then puts a small tuple on a bounded queue (~4 us per call, 0.2 us when disabled, one
core); a background thread polls the queue (``POLL_S``: a put wakes no thread), builds the
Rerun archetypes and logs them, handing the GIL back after each item (``GIL_YIELD_S``). When the queue is full the item is dropped and counted (``stats()``).
The thread is needed: rr.log costs 20-160 us per call here, with tails of milliseconds, and
blocks outright when a gRPC viewer is slow or gone (its channel fills); a blocked log releases
the GIL, so only the telemetry thread waits.

Entity paths (one scheme, the constants below; ``<id>`` is the UGV's robot id):

    uav/camera/{image,tags,centre,target,estimate}   image (px) and overlays
    uav/scene/...                                    3-D scene in N (z up, m)
    uav/series/...                                   UAV time series
    uav/mode, uav/log                                state (StateChange), text log
    ugv/<id>/{encoders,wheels,estimate}/..., ugv/<id>/log
    sim/truth/world/...   truth in W;   sim/truth/in_N/...   true pose in N (drawn with uav/scene)
    sim/truth/series/..., sim/log

``build_blueprint()`` lays all of it out on one screen; ``merge_recordings()`` merges the
processes' .rrd files into one (``rerun rrd optimize``); ``start_rerun_server()`` starts a
loopback gRPC server (optionally saving everything it receives to one file).
"""

from __future__ import annotations

import argparse
import logging
import math
import os
import queue
import shutil
import socket
import subprocess
import sys
import threading
import time
import uuid
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Iterable, Sequence

from pydantic import Field, ValidationError, field_validator

from common.config import StrictModel

log = logging.getLogger(__name__)

APPLICATION_ID = "copa"
TIMELINE = "t"
ENV_RECORDING_ID = "COPA_RERUN_RECORDING_ID"
ENV_TIME_ORIGIN = "COPA_RERUN_TIME_ORIGIN_S"
URL_SCHEMES = ("rerun://", "rerun+http://", "rerun+https://")
LOOPBACK = "127.0.0.1"
LIVE_BATCH_S = 0.2  # rerun's default chunk batching period
FILE_BATCH_S = 1.0

# --------------------------------------------------------------------------------------------
# Entity paths (written once; the agents' loggers use these)
# --------------------------------------------------------------------------------------------

UAV = "uav"
UAV_CAMERA = "uav/camera"  # static Pinhole (intrinsics): the camera view's origin
UAV_IMAGE = "uav/camera/image"  # Image / EncodedImage (pixels: u right, v down, origin top-left)
UAV_TAGS = "uav/camera/tags"  # LineStrips2D: each tag's corners TL TR BR BL (closed), label = id
UAV_IMAGE_CENTRE = "uav/camera/centre"  # static LineStrips2D cross at the principal point
UAV_TARGET_PX = "uav/camera/target"  # Points2D: the bundle pose's (u_I, v_I) (measured)
UAV_ESTIMATE_PX = "uav/camera/estimate"  # Points2D: the estimator's (u_I, v_I)
UAV_SCENE = "uav/scene"  # 3-D, frame N
UAV_SCENE_UGV = "uav/scene/ugv"  # static box + axes at N's origin
UAV_SCENE_BODY = "uav/scene/body"  # Transform3D (p_B_in_N, q_N_B) + static box + axes
UAV_SCENE_CAMERA = "uav/scene/body/camera"  # Transform3D (p_C_in_B, R_B_C(theta)) + static Pinhole
UAV_SCENE_REFERENCE = "uav/scene/reference"  # LineStrips3D (K, 3)
UAV_SCENE_PLAN = "uav/scene/plan"  # LineStrips3D + Points3D (H+1, 3): MPC-predicted positions
UAV_SCENE_UGV_FORECAST = "uav/scene/ugv_forecast"  # LineStrips3D: the UGV's forecast path in N
UAV_SERIES = "uav/series"
UAV_SERIES_IMAGE = "uav/series/image"  # u_I_px, v_I_px
UAV_SERIES_ATTITUDE = "uav/series/attitude"  # gimbal_angle_deg, body_pitch_deg
UAV_SERIES_A_X = "uav/series/target_motion/a_x"  # measured, forecast_first, forecast_1s (m/s^2)
UAV_SERIES_OMEGA_Z = "uav/series/target_motion/omega_z"  # measured, forecast_first, forecast_1s (rad/s)
UAV_SERIES_MPC_TIME = "uav/series/mpc/solve_ms"
UAV_SERIES_MPC_QP = "uav/series/mpc/qp"  # iterations
UAV_SERIES_MPC_DISTURBANCE = "uav/series/mpc/disturbance_m_s2"  # x, y, z: offset-free estimate d in N (when on)
UAV_SERIES_ESTIMATOR = "uav/series/estimator"  # pos_std_m/{x,y,z}, att_std_deg/{roll,pitch,yaw}
UAV_SERIES_LINK = "uav/series/link_age_s"  # <input name>: age of its newest sample (s)
UAV_MODE = "uav/mode"  # StateChange: nominal / degraded / failsafe (and others)
UAV_MPC_STATUS = "uav/mpc_status"  # StateChange: the controller's status, ok / fallback_shift / fallback_hover
UAV_LOG = "uav/log"  # TextLog
UGV = "ugv"
SIM = "sim"
SIM_WORLD = "sim/truth/world"  # 3-D, frame W
SIM_WORLD_UAV = "sim/truth/world/uav"
SIM_WORLD_UGV = "sim/truth/world/ugv"
SIM_WORLD_UAV_PATH = "sim/truth/world/uav_path"
SIM_WORLD_UGV_PATH = "sim/truth/world/ugv_path"
SIM_IN_N = "sim/truth/in_N"  # 3-D, frame N (shown in the N view with uav/scene)
SIM_IN_N_UAV = "sim/truth/in_N/uav"  # Transform3D (true p_B_in_N, q_N_B) + static axes
SIM_SERIES = "sim/truth/series"
SIM_SERIES_IMAGE = "sim/truth/series/image"  # u_I_px, v_I_px (truth)
SIM_SERIES_ATTITUDE = "sim/truth/series/attitude"  # gimbal_angle_deg, body_pitch_deg (truth)
SIM_SERIES_UGV = "sim/truth/series/ugv"  # v_x_m_s, a_x_m_s2, omega_z_rad_s (truth)
SIM_LOG = "sim/log"

DEFAULT_UGV_ID = "ugv1"


def ugv_path(ugv_id: str, *parts: str) -> str:
    """``ugv/<ugv_id>/<parts...>``."""
    return "/".join((UGV, ugv_id, *parts))


# --------------------------------------------------------------------------------------------
# Configuration
# --------------------------------------------------------------------------------------------


class RateLimits(StrictModel):
    """Highest logging rate of each stream class, Hz on the stamps' clock (a call arriving sooner
    after the stream's previous accepted one is skipped and counted)."""

    image_hz: float = Field(15.0, gt=0.0, le=1000.0, description="camera image with its overlays")
    scene_hz: float = Field(15.0, gt=0.0, le=1000.0, description="3-D poses (UAV, camera, truth)")
    path_hz: float = Field(5.0, gt=0.0, le=1000.0, description="3-D paths: reference, MPC plan, UGV forecast, trails")
    series_hz: float = Field(50.0, gt=0.0, le=1000.0, description="control time series (at most the loop rate)")
    health_hz: float = Field(10.0, gt=0.0, le=1000.0, description="estimator std, link ages, encoder counts")

    def period_s(self, stream_class: str) -> float:
        return 1.0 / getattr(self, f"{stream_class}_hz")


class TelemetryConfig(StrictModel):
    """Where telemetry goes and how much of it (YAML section ``telemetry:``).

    connect: gRPC URL of a Rerun viewer/server (``rerun+http://127.0.0.1:9876/proxy``) or None;
    rrd: .rrd file to write (its folder must exist) or None; spawn: start a native viewer on
    127.0.0.1 (needs a display). All off: disabled. recording_id / time_origin_s: None takes the
    environment (``COPA_RERUN_RECORDING_ID``, ``COPA_RERUN_TIME_ORIGIN_S``), then a random id /
    the first stamp. queue_size: items waiting for the logging thread (more are dropped).
    image_jpeg_quality: JPEG-compress camera images (1-100; None: raw pixels, ~300 kB per
    640x480 frame). flush_timeout_s: the longest ``close()`` waits for data to leave (s).
    batch_s: the SDK's chunk batching period (s); None: 0.2 with a viewer (latency), 1.0 to a
    file alone (fewer, larger chunks load faster).
    send_blueprint: send ``build_blueprint()`` as the active layout. ugv_ids: the UGVs the
    blueprint lays out.
    """

    connect: str | None = None
    rrd: str | None = None
    spawn: bool = False
    application_id: str = APPLICATION_ID
    recording_id: str | None = None
    time_origin_s: float | None = Field(None, allow_inf_nan=False)
    queue_size: int = Field(1024, ge=8, le=1_000_000)
    image_jpeg_quality: int | None = Field(80, ge=1, le=100)
    flush_timeout_s: float = Field(2.0, gt=0.0, le=60.0)
    batch_s: float | None = Field(None, gt=0.0, le=10.0)
    send_blueprint: bool = True
    ugv_ids: list[str] = Field(default_factory=lambda: [DEFAULT_UGV_ID], min_length=1)
    rates: RateLimits = RateLimits()

    @field_validator("connect")
    @classmethod
    def _check_url(cls, v: str | None) -> str | None:
        if v is None:
            return v
        if not v.startswith(URL_SCHEMES) or not v.rstrip("/").endswith("/proxy"):
            raise ValueError(f"must look like rerun+http://127.0.0.1:9876/proxy (scheme one of "
                             f"{', '.join(URL_SCHEMES)}, path /proxy), got {v!r}")
        return v

    @field_validator("rrd")
    @classmethod
    def _check_rrd(cls, v: str | None) -> str | None:
        if v is None:
            return v
        p = Path(v)
        if p.suffix != ".rrd":
            raise ValueError(f"must end in .rrd, got {v!r}")
        if p.is_dir():
            raise ValueError(f"is a folder: {v!r}")
        if not p.resolve().parent.is_dir():
            raise ValueError(f"folder does not exist: {str(p.resolve().parent)!r}")
        return v

    @field_validator("recording_id", "application_id")
    @classmethod
    def _check_id(cls, v: str | None) -> str | None:
        if v is not None and (not v or len(v) > 128 or any(c.isspace() for c in v)):
            raise ValueError(f"must be 1-128 characters without spaces, got {v!r}")
        return v

    @property
    def enabled(self) -> bool:
        return bool(self.connect or self.rrd or self.spawn)


def _field_type(field: str):
    """An argparse type that checks a value with ``TelemetryConfig``'s validator of ``field``."""

    def parse(text: str) -> str:
        try:
            TelemetryConfig.model_validate({field: text})
        except ValidationError as err:
            raise argparse.ArgumentTypeError(err.errors()[0]["msg"].removeprefix("Value error, ")) from None
        return text

    parse.__name__ = parse.__qualname__ = f"telemetry_{field}"
    return parse


def add_cli_arguments(parser: argparse.ArgumentParser) -> None:
    """Telemetry options shared by every node's CLI (they override the config's ``telemetry:``)."""
    from common.cliargs import finite_float

    g = parser.add_argument_group("telemetry (Rerun; overrides the config file)")
    g.add_argument("--rerun-connect", type=_field_type("connect"), metavar="URL",
                   help="stream to a Rerun viewer/server, e.g. rerun+http://127.0.0.1:9876/proxy "
                        "(start one with `rerun --serve-grpc --bind 127.0.0.1`; default: off)")
    g.add_argument("--rrd", type=_field_type("rrd"), metavar="FILE",
                   help="write the telemetry to this .rrd file (default: off)")
    g.add_argument("--rerun-spawn", action="store_true", default=None,
                   help="start a native Rerun viewer on 127.0.0.1 and stream to it (needs a display; default: off)")
    g.add_argument("--rerun-recording-id", type=_field_type("recording_id"), metavar="ID",
                   help=f"recording id shared by the processes of one run (default: ${ENV_RECORDING_ID}, else random)")
    g.add_argument("--rerun-time-origin", type=finite_float, metavar="S",
                   help=f"stamp (s, the pipeline's clock) that is t = 0 on the time line "
                        f"(default: ${ENV_TIME_ORIGIN}, else the first stamp logged)")


_CLI_FIELDS = (("rerun_connect", "connect", "--rerun-connect"), ("rrd", "rrd", "--rrd"),
               ("rerun_spawn", "spawn", "--rerun-spawn"), ("rerun_recording_id", "recording_id", "--rerun-recording-id"),
               ("rerun_time_origin", "time_origin_s", "--rerun-time-origin"))


def config_from_cli(args: argparse.Namespace, base: TelemetryConfig | None = None) -> TelemetryConfig:
    """``base`` with the CLI overrides of ``add_cli_arguments`` applied. A bad value raises a
    ValueError with one line naming the option (or the config field)."""
    data = (base or TelemetryConfig()).model_dump()
    for name, fld, _ in _CLI_FIELDS:
        value = getattr(args, name, None)
        if value is not None:
            data[fld] = value
    try:
        return TelemetryConfig.model_validate(data)
    except ValidationError as err:
        e = err.errors()[0]
        fld = str(e["loc"][0]) if e["loc"] else ""
        option = next((opt for name, f, opt in _CLI_FIELDS if f == fld and getattr(args, name, None) is not None),
                      f"telemetry.{'.'.join(str(p) for p in e['loc'])}")
        raise ValueError(f"{option}: {e['msg'].removeprefix('Value error, ')}") from None


def session_env(recording_id: str | None = None, time_origin_s: float | None = None) -> dict[str, str]:
    """Environment variables that put several processes into one recording on one time line
    (a launcher adds them to each child's environment). Defaults: a new id, now (wall clock)."""
    return {
        ENV_RECORDING_ID: recording_id or new_recording_id(),
        ENV_TIME_ORIGIN: repr(float(time.time() if time_origin_s is None else time_origin_s)),
    }


def new_recording_id() -> str:
    return str(uuid.uuid4())


def _resolve_recording_id(cfg: TelemetryConfig) -> str:
    return cfg.recording_id or os.environ.get(ENV_RECORDING_ID) or new_recording_id()


def _resolve_time_origin(cfg: TelemetryConfig) -> float | None:
    if cfg.time_origin_s is not None:
        return cfg.time_origin_s
    raw = os.environ.get(ENV_TIME_ORIGIN)
    if raw is None:
        return None
    try:
        value = float(raw)
    except ValueError:
        value = math.nan
    if not math.isfinite(value):
        log.warning("%s=%r is not a finite number: ignored", ENV_TIME_ORIGIN, raw)
        return None
    return value


# --------------------------------------------------------------------------------------------
# The Telemetry object
# --------------------------------------------------------------------------------------------

LogFn = Callable[..., None]  # fn(rec, *args): builds archetypes and calls rec.log (telemetry thread)

_STOP = object()
_SLOT_TOLERANCE_S = 1e-9
GIL_YIELD_S = 1e-4  # the logging thread sleeps this long after each item (see _run)
POLL_S = 0.01  # and polls an empty queue at this period
SPAWN_SETTLE_S = 2.0  # a spawned viewer that lives this long has its window


@dataclass(frozen=True)
class TelemetryStats:
    """Counters since start: submitted (accepted onto the queue), logged (run by the thread),
    skipped_rate (over a stream's rate limit), dropped_full (queue full), errors (a log call
    raised), rejected (bad arguments: wrong shape, non-finite). dropped_by_stream: per stream."""

    submitted: int
    logged: int
    skipped_rate: int
    dropped_full: int
    errors: int
    rejected: int
    dropped_by_stream: dict[str, int]

    def as_dict(self) -> dict:
        return dict(submitted=self.submitted, logged=self.logged, skipped_rate=self.skipped_rate,
                    dropped_full=self.dropped_full, errors=self.errors, rejected=self.rejected,
                    dropped_by_stream=dict(self.dropped_by_stream))


class Telemetry:
    """One process's Rerun recording stream behind a bounded queue and a logging thread.

    ``submit(stream, stream_class, stamp_s, fn, *args)``: unless the stream logged less than one
    period of ``stream_class`` (``RateLimits``) ago, queue ``fn(rec, *args)`` to run on the
    telemetry thread at time ``stamp_s``. ``static(fn, *args)``: queue a static log (no time).
    ``enabled`` False (no sink configured): both return at once. ``close()`` flushes (bounded by
    ``flush_timeout_s``) and stops the thread. Arrays passed in must not be modified afterwards.
    ``strict``: raise on bad arguments instead of counting them (tests).
    """

    def __init__(self, cfg: TelemetryConfig | None = None, node: str = "copa", strict: bool = False):
        self.cfg = cfg or TelemetryConfig()
        self.node = node
        self.strict = strict
        self.enabled = self.cfg.enabled
        self.recording_id = _resolve_recording_id(self.cfg) if self.enabled else ""
        self.time_origin_s = _resolve_time_origin(self.cfg)
        self._periods = {c: self.cfg.rates.period_s(c) for c in ("image", "scene", "path", "series", "health")}
        self._last: dict[str, float] = {}
        self._next: dict[str, float] = {}
        self._lock = threading.Lock()
        self._submitted = self._logged = self._skipped = self._dropped = self._errors = self._rejected = 0
        self._dropped_by: dict[str, int] = {}
        self._queue: queue.Queue | None = None
        self._thread: threading.Thread | None = None
        self._viewer: subprocess.Popen | None = None
        self.connected = threading.Event()  # set once the sinks are attached
        if self.enabled:
            self._queue = queue.Queue(maxsize=self.cfg.queue_size)
            self._thread = threading.Thread(target=self._run, name=f"telemetry-{node}", daemon=True)
            self._thread.start()

    # -- caller side (control loop): cheap --------------------------------------------------

    def due(self, stream: str, stream_class: str, stamp_s: float) -> bool:
        """Whether ``stream`` may log at ``stamp_s`` under its rate limit (and if so, take the slot).

        The slots lie one period apart (so a 50 Hz input under a 15 Hz limit logs 15 per second,
        not every 4th); after a gap the schedule restarts at the stamp. A stamp before the last
        accepted one (a new run) is accepted and restarts the schedule."""
        if not self.enabled:
            return False
        period = self._periods[stream_class]
        with self._lock:
            slot = self._next.get(stream)
            last = self._last.get(stream)
            if slot is not None and last <= stamp_s < slot - _SLOT_TOLERANCE_S:
                self._skipped += 1
                return False
            if slot is None or stamp_s < last or stamp_s >= slot + period:  # first, a new run, a gap
                self._next[stream] = stamp_s + period
            else:
                self._next[stream] = slot + period
            self._last[stream] = stamp_s
            return True

    def submit(self, stream: str, stream_class: str, stamp_s: float, fn: LogFn, *args: Any) -> bool:
        """Rate-limit, then queue ``fn(rec, *args)`` at ``stamp_s``; True when queued."""
        if not self.enabled or not self.due(stream, stream_class, stamp_s):
            return False
        return self.enqueue(stream, stamp_s, fn, *args)

    def enqueue(self, stream: str, stamp_s: float | None, fn: LogFn, *args: Any) -> bool:
        """Queue without a rate limit (events, or after ``due``); ``stamp_s`` None: static."""
        if not self.enabled:
            return False
        if stamp_s is not None and self.time_origin_s is None:
            with self._lock:
                if self.time_origin_s is None:
                    self.time_origin_s = float(stamp_s)
        try:
            self._queue.put_nowait((stream, stamp_s, fn, args))
        except queue.Full:
            with self._lock:
                self._dropped += 1
                self._dropped_by[stream] = self._dropped_by.get(stream, 0) + 1
            return False
        with self._lock:
            self._submitted += 1
        return True

    def static(self, stream: str, fn: LogFn, *args: Any) -> bool:
        """Queue a static log (``fn`` must pass ``static=True`` to ``rec.log``)."""
        return self.enqueue(stream, None, fn, *args)

    def reject(self, what: str) -> None:
        """Count an argument the logger refused (raise it in strict mode)."""
        if self.strict:
            raise ValueError(what)
        with self._lock:
            self._rejected += 1
            first = self._rejected == 1
        if first:
            log.warning("telemetry: rejected %s (further rejections only counted)", what)

    def stats(self) -> TelemetryStats:
        with self._lock:
            return TelemetryStats(self._submitted, self._logged, self._skipped, self._dropped,
                                  self._errors, self._rejected, dict(self._dropped_by))

    def pending(self) -> int:
        """Items queued or being logged."""
        return self._queue.unfinished_tasks if self._queue is not None else 0

    def wait_idle(self, timeout_s: float = 10.0) -> bool:
        """Block until everything queued so far is logged (False on timeout). For tests and
        tools, not for control loops."""
        if self._queue is None:
            return True
        deadline = time.monotonic() + timeout_s
        q = self._queue
        with q.all_tasks_done:
            while q.unfinished_tasks:
                remaining = deadline - time.monotonic()
                if remaining <= 0.0:
                    return False
                q.all_tasks_done.wait(remaining)
        return True

    def close(self, timeout_s: float | None = None) -> None:
        """Log what is queued, flush the sinks and stop (waits at most about ``timeout_s``,
        default ``flush_timeout_s`` plus the time to drain the queue, never forever)."""
        if self._thread is None:
            return
        timeout_s = self.cfg.flush_timeout_s + 5.0 if timeout_s is None else timeout_s
        deadline = time.monotonic() + timeout_s
        try:
            self._queue.put(_STOP, timeout=max(0.0, timeout_s))
        except queue.Full:
            log.warning("telemetry: queue still full after %.1f s; stopping without flushing", timeout_s)
        self._thread.join(max(0.0, deadline - time.monotonic()))
        if self._thread.is_alive():
            log.warning("telemetry: the logging thread did not finish within %.1f s (a sink is blocked)", timeout_s)
        self._thread = None

    def __enter__(self) -> "Telemetry":
        return self

    def __exit__(self, *_exc) -> None:
        self.close()

    # -- telemetry thread -------------------------------------------------------------------

    def _run(self) -> None:
        rec = None
        try:
            rec = self._open()
        except Exception as err:  # noqa: BLE001 - a sink that cannot open disables telemetry, never the node
            log.error("telemetry: cannot open the Rerun sinks: %s", err)
        self.connected.set()
        while True:
            try:
                item = self._queue.get_nowait()
            except queue.Empty:
                # poll instead of blocking in get(): then a caller's put wakes no thread (on one
                # core a woken logging thread preempts the control loop at every put)
                time.sleep(POLL_S)
                continue
            if item is _STOP:
                self._queue.task_done()
                break
            if rec is None:
                self._queue.task_done()
                continue
            stream, stamp_s, fn, args = item
            try:
                if stamp_s is not None:
                    rec.set_time(TIMELINE, duration=float(stamp_s) - (self.time_origin_s or 0.0))
                fn(rec, *args)
                with self._lock:
                    self._logged += 1
            except Exception as err:  # noqa: BLE001 - a bad log call is counted, never fatal
                with self._lock:
                    self._errors += 1
                    first = self._errors == 1
                if first:
                    log.warning("telemetry: logging %s failed: %s (further failures only counted)", stream, err)
            finally:
                self._queue.task_done()
            # Hand the GIL over: a control loop waking up while this thread runs Python would
            # otherwise wait up to the interpreter's 5 ms switch interval (measured: logging p99
            # 4-5 ms without, 0.4-1 ms with, on one core); sleep(0) may re-take it at once.
            time.sleep(GIL_YIELD_S)
        if rec is not None:
            try:
                rec.flush(timeout_sec=self.cfg.flush_timeout_s)
            except Exception as err:  # noqa: BLE001 - rerun raises on a flush timeout
                log.warning("telemetry: flush incomplete: %s", err)
            try:
                rec.disconnect()
            except Exception as err:  # noqa: BLE001
                log.warning("telemetry: disconnect: %s", err)

    def _open(self):
        """The recording stream with its sinks (a gRPC sink to an unreachable URL blocks here
        for ~5 s, on this thread only; the queue meanwhile fills and drops)."""
        import rerun as rr

        blueprint = build_blueprint(self.cfg.ugv_ids) if self.cfg.send_blueprint else None
        live = bool(self.cfg.connect or self.cfg.spawn)
        batch_s = self.cfg.batch_s or (LIVE_BATCH_S if live else FILE_BATCH_S)
        rec = rr.RecordingStream(self.cfg.application_id, recording_id=self.recording_id,
                                 batcher_config=rr.ChunkBatcherConfig(flush_tick=batch_s))
        urls = [self.cfg.connect] if self.cfg.connect else []
        if self.cfg.spawn:
            self._viewer, spawn_url = spawn_viewer()
            urls.append(spawn_url)
        sinks = [rr.GrpcSink(u) for u in urls]
        if self.cfg.rrd:
            sinks.append(rr.FileSink(self.cfg.rrd))
        rec.set_sinks(*sinks)
        if blueprint is not None:
            rec.send_blueprint(blueprint, make_active=True, make_default=True)
        log.info("telemetry %s: recording %s to %s", self.node, self.recording_id,
                 ", ".join(urls + ([self.cfg.rrd] if self.cfg.rrd else [])))
        return rec


# --------------------------------------------------------------------------------------------
# The blueprint: everything on one screen
# --------------------------------------------------------------------------------------------


def build_blueprint(ugv_ids: Sequence[str] = (DEFAULT_UGV_ID,), window_s: float = 30.0):
    """The one-screen layout (a ``rerun.blueprint.Blueprint``).

    Top row: the camera image with the tags, the image centre and the target; the 3-D scene in
    N (UAV, camera frustum, reference, MPC plan, UGV forecast, true pose); the truth in W (the
    eye follows the UGV) above the lanes of the UAV's mode and the MPC's status, and the text
    log. Below, a 5x2 grid of time series over the last ``window_s`` seconds: image plane,
    gimbal / body pitch, a_x, omega_z, UGV odometry; MPC step time, OSQP iterations, estimator
    position and attitude std, the ages of the inputs the control loop uses (camera detection,
    UGV motion, autopilot attitude).
    """
    import rerun.blueprint as rrb

    ugv_ids = list(ugv_ids)
    window = rrb.VisibleTimeRange(TIMELINE, start=rrb.TimeRangeBoundary.cursor_relative(seconds=-window_s),
                                  end=rrb.TimeRangeBoundary.cursor_relative())
    legend = rrb.PlotLegend(rrb.Corner2D.LeftTop)

    def plot(name: str, contents: list[str]):
        return rrb.TimeSeriesView(name=name, contents=contents, time_ranges=window, plot_legend=legend)

    odometry = []
    for u in ugv_ids:
        odometry += [ugv_path(u, "wheels") + "/**", ugv_path(u, "estimate", "v_x_m_s"), ugv_path(u, "estimate", "valid")]
    series = [
        plot("image plane u_I, v_I (px)", [f"{UAV_SERIES_IMAGE}/**", f"{SIM_SERIES_IMAGE}/**"]),
        plot("gimbal angle, body pitch (deg)", [f"{UAV_SERIES_ATTITUDE}/**", f"{SIM_SERIES_ATTITUDE}/**"]),
        plot("UGV a_x (m/s²): measured, forecast", [f"{UAV_SERIES_A_X}/**", f"{SIM_SERIES_UGV}/a_x_m_s2"]),
        plot("UGV ω_z (rad/s): measured, forecast", [f"{UAV_SERIES_OMEGA_Z}/**", f"{SIM_SERIES_UGV}/omega_z_rad_s"]),
        plot("UGV wheels, v_x (m/s)", odometry + [f"{SIM_SERIES_UGV}/v_x_m_s"]),
        plot("MPC step (ms)", [UAV_SERIES_MPC_TIME]),
        plot("OSQP iterations", [f"{UAV_SERIES_MPC_QP}/**"]),
        plot("unmodelled acceleration d_N (m/s²)", [f"{UAV_SERIES_MPC_DISTURBANCE}/**"]),
        plot("estimator σ position (m)", [f"{UAV_SERIES_ESTIMATOR}/pos_std_m/**"]),
        plot("estimator σ attitude (deg)", [f"{UAV_SERIES_ESTIMATOR}/att_std_deg/**"]),
        plot("input ages (s)", [f"{UAV_SERIES_LINK}/**"]),
    ]
    top = rrb.Horizontal(
        rrb.Spatial2DView(name="camera", origin=UAV_CAMERA),
        rrb.Spatial3DView(name="scene in N (UGV frame)", origin="/",
                          contents=[f"{UAV_SCENE}/**", f"{SIM_IN_N}/**"],
                          eye_controls=rrb.EyeControls3D(position=[-4.5, -4.0, 5.0], look_target=[0.0, 0.0, 1.3],
                                                         eye_up=[0.0, 0.0, 1.0])),
        rrb.Vertical(
            rrb.Spatial3DView(name="truth in W", origin="/", contents=[f"{SIM_WORLD}/**"],
                              eye_controls=rrb.EyeControls3D(position=[-12.0, -12.0, 10.0], look_target=[0.0, 0.0, 0.0],
                                                             tracking_entity=SIM_WORLD_UGV, eye_up=[0.0, 0.0, 1.0])),
            rrb.StateTimelineView(name="UAV mode, MPC status", contents=[UAV_MODE, UAV_MPC_STATUS], time_ranges=window),
            rrb.TextLogView(name="log", contents=[UAV_LOG, SIM_LOG] + [ugv_path(u, "log") for u in ugv_ids],
                            columns=rrb.TextLogColumns(text_log_columns=["LogLevel", "Body"])),
            row_shares=[2.5, 1.7, 1.9],
        ),
        column_shares=[1.25, 1.3, 1.1],
    )
    return rrb.Blueprint(
        rrb.Vertical(top, rrb.Grid(*series, grid_columns=5), row_shares=[1.1, 1.0]),
        rrb.TimePanel(state="collapsed", timeline=TIMELINE, play_state="following"),
        rrb.BlueprintPanel(state="collapsed"),
        rrb.SelectionPanel(state="collapsed"),
        collapse_panels=True,
    )


# --------------------------------------------------------------------------------------------
# The rerun binary: one file from several processes, a loopback server, a local viewer
# --------------------------------------------------------------------------------------------


def rerun_binary() -> str:
    """Path of the rerun CLI binary (the one bundled with rerun-sdk, not its Python wrapper,
    so that signals reach it): ``$RERUN_CLI_PATH``, the ``rerun_cli`` package, then PATH."""
    env = os.environ.get("RERUN_CLI_PATH")
    if env:
        return env
    try:
        import rerun_cli

        bundled = Path(rerun_cli.__file__).parent / ("rerun.exe" if sys.platform.startswith("win") else "rerun")
        if bundled.exists():
            return str(bundled)
    except ImportError:
        pass
    found = shutil.which("rerun")
    if found is None:
        raise FileNotFoundError("the rerun CLI was not found (install rerun-sdk)")
    return found


def _rerun_env() -> dict[str, str]:
    env = dict(os.environ)
    env.setdefault("RERUN_ANALYTICS", "0")
    return env


def read_store_ids(path: str | Path) -> list[tuple[str, str]]:
    """(application_id, recording_id) of each recording store in an .rrd file."""
    from rerun.chunk import RrdReader

    return [(s.application_id, s.recording_id) for s in RrdReader(str(path)).recordings()]


def merge_recordings(inputs: Iterable[str | Path], out: str | Path, timeout_s: float = 120.0) -> Path:
    """Merge the .rrd files that several processes wrote into ONE recording in ``out``.

    The inputs must hold one and the same recording (same application and recording id: the
    processes shared ``COPA_RERUN_RECORDING_ID``); files of different recordings are refused
    (ValueError) rather than silently shown as several. Runs ``rerun rrd optimize`` (a merge
    that also compacts the many small chunks a live logger writes: ~13x fewer chunks and ~3x
    smaller here, and a viewer loads it that much faster) and ``rerun rrd verify`` on the
    result; a failure raises RuntimeError with rerun's message. Each process's (identical)
    blueprint is kept.
    """
    paths = [Path(p) for p in inputs]
    if not paths:
        raise ValueError("merge_recordings: no input files")
    for p in paths:
        if not p.is_file():
            raise ValueError(f"merge_recordings: not a file: {p}")
    ids = {}
    for p in paths:
        stores = read_store_ids(p)
        if len(stores) != 1:
            raise ValueError(f"merge_recordings: {p} holds {len(stores)} recordings, expected 1")
        ids[p] = stores[0]
    if len(set(ids.values())) != 1:
        listing = ", ".join(f"{p.name}: {rid}" for p, (_, rid) in ids.items())
        raise ValueError(f"merge_recordings: the files hold different recordings ({listing}); "
                         f"run the processes with one {ENV_RECORDING_ID}")
    out = Path(out)
    tmp = out.with_name(out.name + ".part")
    exe = rerun_binary()
    for cmd in ([exe, "rrd", "optimize", *map(str, paths), "-o", str(tmp)], [exe, "rrd", "verify", str(tmp)]):
        done = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout_s, env=_rerun_env())
        if done.returncode != 0:
            tmp.unlink(missing_ok=True)
            tail = (done.stderr or done.stdout).strip().splitlines()[-3:]
            raise RuntimeError(f"{' '.join(cmd[1:3])} failed ({done.returncode}): {' | '.join(tail)}")
    tmp.replace(out)
    return out


def verify_rrd(path: str | Path, timeout_s: float = 60.0) -> None:
    """``rerun rrd verify``; RuntimeError with rerun's message if the file does not load."""
    done = subprocess.run([rerun_binary(), "rrd", "verify", str(path)], capture_output=True, text=True,
                          timeout=timeout_s, env=_rerun_env())
    if done.returncode != 0:
        raise RuntimeError(f"rrd verify {path}: {(done.stderr or done.stdout).strip().splitlines()[-1:]}")


def free_port(host: str = LOOPBACK) -> int:
    with socket.socket() as s:
        s.bind((host, 0))
        return s.getsockname()[1]


def grpc_url(port: int, host: str = LOOPBACK) -> str:
    return f"rerun+http://{host}:{port}/proxy"


def wait_for_port(port: int, timeout_s: float, host: str = LOOPBACK, proc: subprocess.Popen | None = None) -> bool:
    """Poll until something accepts TCP connections on host:port (False on timeout or if
    ``proc`` exits first)."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if proc is not None and proc.poll() is not None:
            return False
        try:
            with socket.create_connection((host, port), timeout=0.2):
                return True
        except OSError:
            time.sleep(0.05)
    return False


def start_rerun_server(port: int | None = None, save: str | Path | None = None,
                       timeout_s: float = 15.0) -> tuple[subprocess.Popen, str]:
    """Start ``rerun --serve-grpc --bind 127.0.0.1`` (no viewer) on ``port`` (None: a free one),
    optionally saving everything it receives to ``save`` (the "one process receives the
    others' streams" way to one file). Returns (process, URL for ``--rerun-connect``); stop it
    with SIGINT (it then finishes the file) or ``stop_process``. RuntimeError if it does not
    listen within ``timeout_s``."""
    port = port or free_port()
    cmd = [rerun_binary(), "--serve-grpc", "--bind", LOOPBACK, "--port", str(port)]
    if save is not None:
        cmd += ["--save", str(save)]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, env=_rerun_env())
    if not wait_for_port(port, timeout_s, proc=proc):
        stop_process(proc)
        err = proc.stderr.read().decode(errors="replace").strip().splitlines()[-1:] if proc.stderr else ""
        raise RuntimeError(f"rerun server did not listen on {LOOPBACK}:{port} within {timeout_s} s {err}")
    return proc, grpc_url(port)


def spawn_viewer(port: int | None = None, timeout_s: float = 15.0) -> tuple[subprocess.Popen, str]:
    """Start a native Rerun viewer whose gRPC server binds 127.0.0.1 (``rr.spawn`` would bind
    all interfaces); it outlives this process. Returns (process, URL)."""
    port = port or free_port()
    cmd = [rerun_binary(), "--bind", LOOPBACK, "--port", str(port), "--hide-welcome-screen", "--expect-data-soon"]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=_rerun_env(),
                            start_new_session=True)
    if not wait_for_port(port, timeout_s, proc=proc):
        stop_process(proc)
        raise RuntimeError(f"the Rerun viewer did not start on {LOOPBACK}:{port} (no display?)")
    try:  # without a display it listens, then exits when it fails to open its window
        proc.wait(SPAWN_SETTLE_S)
    except subprocess.TimeoutExpired:
        return proc, grpc_url(port)
    raise RuntimeError(f"the Rerun viewer exited right after starting (code {proc.returncode}; no display?)")


def stop_process(proc: subprocess.Popen, timeout_s: float = 10.0) -> int | None:
    """SIGINT, then SIGKILL after ``timeout_s``; returns the exit code."""
    import signal

    if proc.poll() is None:
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(timeout_s)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(timeout_s)
    return proc.returncode


# --------------------------------------------------------------------------------------------
# Small log functions shared by the loggers (run on the telemetry thread: fn(rec, ...))
# --------------------------------------------------------------------------------------------


def log_scalars(rec, pairs: Sequence[tuple[str, float]]) -> None:
    """One ``Scalars`` per (path, value); non-finite values are skipped (a gap in the plot)."""
    import rerun as rr

    for path, value in pairs:
        if value is not None and math.isfinite(value):
            rec.log(path, rr.Scalars(float(value)))


def log_series_styles(rec, styles: Sequence[tuple[str, str, tuple[int, int, int]]]) -> None:
    """Static ``SeriesLines`` (legend name, colour RGB) per (path, name, colour)."""
    import rerun as rr

    for path, name, color in styles:
        rec.log(path, rr.SeriesLines(names=name, colors=[color], widths=1.5), static=True)


def log_text(rec, path: str, text: str, level: str) -> None:
    import rerun as rr

    rec.log(path, rr.TextLog(text, level=level))


def text_event(tele: Telemetry, path: str, stamp_s: float, text: str, level: str = "INFO") -> bool:
    """Queue a text-log entry (not rate-limited; dropped only when the queue is full)."""
    return tele.enqueue(path, stamp_s, log_text, path, str(text), level)


# colours of the blueprint's series and 3-D items (RGB)
COLOR_MEASURED = (31, 119, 180)
COLOR_ESTIMATE = (31, 119, 180)
COLOR_TRUTH = (120, 120, 120)
COLOR_FORECAST = (255, 127, 14)
COLOR_FORECAST_AHEAD = (214, 39, 40)
COLOR_PLAN = (255, 127, 14)
COLOR_REFERENCE = (160, 160, 160)
COLOR_UGV = (44, 160, 44)
COLOR_UAV = (31, 119, 180)
COLOR_ALT = (148, 103, 189)
