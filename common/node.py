"""What every node (``copa ugv``, ``copa sim ugv``, ``copa uav``, ...) needs, once.

- ``ExitStatus``: why a node ended = its process exit code (table below).
- ``install_stop_handlers()``: SIGINT and SIGTERM set a ``threading.Event``; every wait in a node
  is ``stop.wait(timeout)`` (never a bare ``time.sleep``), so the node ends promptly whatever it
  waits for. A second signal while stopping raises ``KeyboardInterrupt`` (SIGINT) or
  ``SystemExit(143)`` (SIGTERM) in the main thread, for a node that hangs in a bug.
- ``configure_logging(level)``: the one log format (stderr; journald adds its own time stamp,
  the format keeps one for terminals and log files).
- ``StatusReporter``: an ``AgentStatus`` every ``period_s`` on the node's status topic and one
  log line ``status k=v ...`` with the same counters.
- ``InputSet``: one view over the health of several inputs (openpilot ``SubMaster``): each input
  is anything with ``health(now) -> InputHealth`` and ``counters() -> dict`` (a
  ``common.transport.Subscription``, an encoder driver, a MAVLink stream ...).
- ``run_node(name, body)``: the CLI edge: installs the handlers, runs ``body(stop)`` and turns
  every known failure into its exit status with one line on stderr (never a traceback, except for
  an unexpected bug: ``FAILURE``, logged with its traceback).

Exit statuses (add members at the end; never renumber):

===================  ====  =============================================================
OK                   0     ran to its end (duration, scenario over) or stopped by a signal
FAILURE              1     an unexpected error (a bug): logged with its traceback
CONFIG_ERROR         2     bad config file, CLI value, missing file or certificate (one line)
TRANSPORT_ERROR      3     the Zenoh session could not be opened (port taken, TLS files rejected)
DEVICE_ERROR         4     a device could not be opened or went silent (serial port, MAVLink, camera)
FAILSAFE             5     the node ended its task on a failsafe (e.g. the UAV landed on lost inputs)
===================  ====  =============================================================
"""

from __future__ import annotations

import enum
import logging
import signal
import sys
import threading
import time
from typing import Callable, Iterable, Mapping, Protocol

from common.config import ConfigError
from common.health import MAX_COUNTER, InputHealth

log = logging.getLogger(__name__)

LOG_FORMAT = "%(asctime)s %(levelname)s %(name)s: %(message)s"
LOG_LEVELS = ("DEBUG", "INFO", "WARNING", "ERROR")


class ExitStatus(enum.IntEnum):
    """Why a node ended; the process exit code (see the module docstring)."""

    OK = 0
    FAILURE = 1
    CONFIG_ERROR = 2
    TRANSPORT_ERROR = 3
    DEVICE_ERROR = 4
    FAILSAFE = 5


class NodeError(Exception):
    """A failure that ends a node with ``status`` and one line of text (no traceback)."""

    status: ExitStatus = ExitStatus.FAILURE

    def __init__(self, message: str, status: ExitStatus | None = None):
        super().__init__(message)
        if status is not None:
            self.status = status


class TransportError(NodeError):
    """The transport (Zenoh session) cannot be opened."""

    status = ExitStatus.TRANSPORT_ERROR


class DeviceError(NodeError):
    """A device cannot be opened or stopped answering."""

    status = ExitStatus.DEVICE_ERROR


# --------------------------------------------------------------------------------------------
# Stop handlers, logging
# --------------------------------------------------------------------------------------------


def install_stop_handlers(stop: threading.Event | None = None,
                          signals: Iterable[int] = (signal.SIGINT, signal.SIGTERM)) -> threading.Event:
    """SIGINT and SIGTERM (systemd's stop) set ``stop`` (made if None) and return it.

    The first signal only sets the event (the node finishes its step, closes its session and
    returns ``OK``); a second one raises in the main thread (see the module docstring). Outside
    the main thread (no signals there) the event is returned without handlers.
    """
    stop = stop if stop is not None else threading.Event()
    if threading.current_thread() is not threading.main_thread():
        return stop

    def handler(signum, _frame):
        if stop.is_set():
            if signum == signal.SIGINT:
                raise KeyboardInterrupt
            raise SystemExit(128 + signum)
        log.info("signal %s: stopping", signal.Signals(signum).name)
        stop.set()

    for sig in signals:
        signal.signal(sig, handler)
    return stop


def configure_logging(level: str | int = "INFO", stream=None) -> None:
    """The one log format on stderr (or ``stream``); replaces handlers set before."""
    if isinstance(level, str):
        if level.upper() not in LOG_LEVELS:
            raise ConfigError(f"log level {level!r}: expected one of {', '.join(LOG_LEVELS)}")
        level = level.upper()
    logging.basicConfig(level=level, format=LOG_FORMAT, stream=stream or sys.stderr, force=True)


def one_line(err: BaseException | str) -> str:
    """An error's text on one line (multi-line config errors joined with '; ')."""
    parts = [p.strip() for p in str(err).splitlines() if p.strip()]
    if len(parts) > 1 and parts[0].endswith(":"):
        return parts[0] + " " + "; ".join(parts[1:])
    return "; ".join(parts)


def run_node(name: str, body: Callable[[threading.Event], int | ExitStatus],
             stop: threading.Event | None = None) -> int:
    """Run ``body(stop)`` as the node ``name`` (e.g. 'copa ugv'); returns its exit status.

    ConfigError / ValueError (pydantic's ValidationError too) -> CONFIG_ERROR, NodeError -> its
    status, each as one line ``<name>: <text>`` on stderr; ModuleNotFoundError propagates (the
    ``copa`` edge names the missing extra); any other exception -> FAILURE with its traceback in
    the log.
    """
    stop = install_stop_handlers(stop)
    try:
        return int(body(stop))
    except NodeError as err:
        print(f"{name}: {one_line(err)}", file=sys.stderr)
        return int(err.status)
    except (ConfigError, ValueError) as err:
        print(f"{name}: {one_line(err)}", file=sys.stderr)
        return int(ExitStatus.CONFIG_ERROR)
    except KeyboardInterrupt:
        return 130
    except ModuleNotFoundError:
        raise  # the CLI names the missing extra (experiments.cli.main)
    except Exception:  # noqa: BLE001 - a bug: keep the traceback for the report
        log.exception("%s failed", name)
        return int(ExitStatus.FAILURE)


# --------------------------------------------------------------------------------------------
# Inputs
# --------------------------------------------------------------------------------------------


class HealthSource(Protocol):
    """Anything an ``InputSet`` can watch."""

    def health(self, now: float | None = None) -> InputHealth: ...

    def counters(self) -> dict[str, int]: ...


class InputSet:
    """One view over the health of a node's inputs (openpilot ``SubMaster``).

    ``InputSet({"encoders": driver, "motion": subscription})``; ``health()`` gives each input's
    ``InputHealth``; ``all_valid()`` / ``all_alive()`` over all (or the named) inputs;
    ``failing()`` names the inputs that are not valid; ``counters()`` every input's counters as
    ``<input>_<counter>``; ``notes()`` one 'ok' or failing-check text per input.
    ``now`` (monotonic s) is passed to every source; leave it None unless the sources share a
    test clock.
    """

    def __init__(self, inputs: Mapping[str, HealthSource] | None = None):
        self._inputs: dict[str, HealthSource] = {}
        for name, src in (inputs or {}).items():
            self.add(name, src)

    def add(self, name: str, source: HealthSource) -> HealthSource:
        if name in self._inputs:
            raise ValueError(f"input {name!r} already in the set")
        if not callable(getattr(source, "health", None)) or not callable(getattr(source, "counters", None)):
            raise TypeError(f"input {name!r}: {type(source).__name__} has no health()/counters()")
        self._inputs[name] = source
        return source

    def __getitem__(self, name: str) -> HealthSource:
        return self._inputs[name]

    def __contains__(self, name: object) -> bool:
        return name in self._inputs

    def names(self) -> list[str]:
        return list(self._inputs)

    def health(self, now: float | None = None) -> dict[str, InputHealth]:
        return {name: src.health(now) for name, src in self._inputs.items()}

    def _select(self, names: Iterable[str] | None) -> list[str]:
        if names is None:
            return list(self._inputs)
        names = list(names)
        unknown = [n for n in names if n not in self._inputs]
        if unknown:
            raise KeyError(f"unknown input(s) {unknown}; known: {list(self._inputs)}")
        return names

    def all_valid(self, now: float | None = None, names: Iterable[str] | None = None) -> bool:
        return all(self._inputs[n].health(now).valid for n in self._select(names))

    def all_alive(self, now: float | None = None, names: Iterable[str] | None = None) -> bool:
        return all(self._inputs[n].health(now).alive for n in self._select(names))

    def failing(self, now: float | None = None) -> list[str]:
        return [n for n, h in self.health(now).items() if not h.valid]

    def counters(self) -> dict[str, int]:
        out: dict[str, int] = {}
        for name, src in self._inputs.items():
            for k, v in src.counters().items():
                out[f"{name}_{k}"] = int(v)
        return out

    def notes(self, now: float | None = None) -> dict[str, str]:
        return {name: h.summary() for name, h in self.health(now).items()}


# --------------------------------------------------------------------------------------------
# Status
# --------------------------------------------------------------------------------------------


class StatusReporter:
    """Publishes an ``AgentStatus`` every ``period_s`` and logs one line with the same counters.

    agent: 'role/id' (e.g. 'ugv/ugv1'); publisher: on the node's status topic (None: log only);
    counters / notes: callables giving the current values; loop_rate_hz: callable giving the
    main loop's measured rate (Hz); clock: wall-clock s (the status ``stamp_s``).
    ``maybe_publish(now)`` publishes when due (call it every loop step); ``publish(now)`` now.
    """

    def __init__(
        self,
        agent: str,
        publisher,
        period_s: float,
        counters: Callable[[], Mapping[str, int]],
        *,
        notes: Callable[[], Mapping[str, str]] | None = None,
        loop_rate_hz: Callable[[], float] | None = None,
        clock: Callable[[], float] = time.time,
        logger: logging.Logger | None = None,
    ):
        if not period_s > 0:
            raise ValueError(f"period_s must be positive, got {period_s}")
        self.agent = agent
        self.publisher = publisher
        self.period_s = float(period_s)
        self._counters = counters
        self._notes = notes
        self._loop_rate = loop_rate_hz
        self._clock = clock
        self._log = logger or log
        self.t_start_s = clock()
        self._next_s = self.t_start_s + self.period_s
        self.published = 0
        self.last = None

    def maybe_publish(self, now: float | None = None):
        """Publish if a period has passed since the last one; returns the status or None."""
        now = self._clock() if now is None else now
        if now < self._next_s:
            return None
        self._next_s = max(self._next_s + self.period_s, now)
        return self.publish(now)

    def publish(self, now: float | None = None):
        from common.messages import AgentStatus

        now = self._clock() if now is None else now
        counters = {str(k)[:64]: max(0, min(MAX_COUNTER, int(v))) for k, v in self._counters().items()}
        notes = {str(k)[:64]: str(v)[:256] for k, v in (self._notes() if self._notes else {}).items()}
        rate = float(self._loop_rate()) if self._loop_rate is not None else 0.0
        status = AgentStatus(stamp_s=now, agent=self.agent, uptime_s=max(0.0, now - self.t_start_s),
                             loop_rate_hz=max(0.0, rate), counters=counters, notes=notes)
        if self.publisher is not None:
            self.publisher.put(status)
        self.published += 1
        self.last = status
        # the log line keeps what is not zero (the message carries every counter)
        text = " ".join(f"{k}={v}" for k, v in sorted(counters.items()) if v) or "(all counters 0)"
        bad = {k: v for k, v in notes.items() if v not in ("ok", "")}
        self._log.info("status %s%s", text, "".join(f" {k}:{v}" for k, v in sorted(bad.items())))
        return status
