"""The UGV agent: encoders -> odometry -> ``copa/<fleet>/ugv/<id>/motion`` at 50 Hz.

``UGVAgent.step()`` (called by a ``common.rate.RateLoop`` at ``publish_rate_hz``) folds every
new encoder reading into ``DiffDriveOdometry`` and publishes the latest ``UGVMotionEstimate``
(``stamp_s`` = time of its reading; ``seq`` and ``sent_s`` from the publisher). The estimate is
flagged invalid until the odometry is warm and whenever the newest reading is older than
``stale_after_s``. Every ``status_period_s`` it publishes an ``AgentStatus`` on
``copa/<fleet>/ugv/<id>/status`` and logs one line with the same counters (including malformed
encoder payloads, which are counted and dropped, never fatal).

``main(cfg)`` wires it to Zenoh and the configured encoder driver, declares the liveliness token
``copa/<fleet>/alive/ugv/<id>``, and runs until SIGINT/SIGTERM or ``duration_s``. With
``cfg.telemetry`` set (``--rerun-connect`` / ``--rrd``) it also logs the encoder readings and the
published estimates to Rerun (``ugv_agent.telemetry``; off: no cost).
"""

from __future__ import annotations

import enum
import logging
import signal
import threading
import time
from typing import Callable

from common.config import UGVConfig
from common.messages import AgentStatus, UGVMotionEstimate
from common.rate import RateLoop
from common.telemetry import Telemetry
from common.topics import topic
from common.transport import Transport, ZenohTransport
from ugv_agent.config import UGVAgentConfig
from ugv_agent.encoders import EncoderDriver, make_driver
from ugv_agent.odometry import DiffDriveOdometry, MotionEstimate
from ugv_agent.telemetry import UGVTelemetry

log = logging.getLogger(__name__)

ROLE = "ugv"


class ExitStatus(enum.IntEnum):
    """Why ``main`` returned (the process exit code)."""

    OK = 0  # duration reached or stopped by a signal
    CONFIG_ERROR = 2
    TRANSPORT_ERROR = 3


class UGVAgent:
    """One UGV's odometry node. ``transport`` and ``driver`` are passed in (Zenoh or in-memory;
    sim or serial encoders), so robot, simulation and unit tests run this same code.
    ``wall_clock``: s, the clock the encoder stamps use (``time.time``). ``telemetry``: an
    optional Rerun logger (``UGVTelemetry``)."""

    def __init__(
        self,
        cfg: UGVAgentConfig,
        ugv: UGVConfig,
        transport: Transport,
        driver: EncoderDriver,
        wall_clock: Callable[[], float] = time.time,
        telemetry: UGVTelemetry | None = None,
    ):
        self.cfg = cfg
        self.transport = transport
        self.driver = driver
        self.odometry = DiffDriveOdometry(ugv, cfg.odometry)
        self.motion_pub = transport.publisher(topic("ugv_motion"), cfg.robot_id)
        self.status_pub = transport.publisher(topic("ugv_status"), cfg.robot_id)
        self._clock = wall_clock
        self._t_start = wall_clock()
        self._next_status = self._t_start + cfg.status_period_s
        self.loop: RateLoop | None = None
        self.estimate: MotionEstimate | None = None
        self.invalid_published = 0
        self.telemetry = telemetry

    def step(self) -> None:
        """Fold in new readings, publish the latest estimate; the status when it is due."""
        tele = self.telemetry
        resets = self.odometry.resets
        for reading in self.driver.poll():
            self.estimate = self.odometry.update(reading)
            if tele is not None:
                tele.reading(reading.stamp_s, reading.left_ticks, reading.right_ticks)
        now = self._clock()
        msg = self._message(now)
        self.motion_pub.put(msg)
        if tele is not None:
            tele.estimate(msg.stamp_s, msg.v_x, msg.a_x, msg.omega_z, msg.valid,
                          msg.v_x_valid, msg.a_x_valid, msg.omega_z_valid)
            if self.odometry.resets != resets:
                tele.text(now, f"odometry reset after a gap (resets: {self.odometry.resets})", "WARN")
        if now >= self._next_status:
            self._next_status = max(self._next_status + self.cfg.status_period_s, now)
            self.publish_status(now)

    def _message(self, now: float) -> UGVMotionEstimate:
        e = self.estimate
        if e is None:
            msg = UGVMotionEstimate(stamp_s=now, v_x=0.0, a_x=0.0, omega_z=0.0, valid=False,
                                    v_x_valid=False, a_x_valid=False, omega_z_valid=False)
        else:
            fresh = now - e.stamp_s <= self.cfg.stale_after_s
            msg = UGVMotionEstimate(
                stamp_s=e.stamp_s, v_x=e.v_x, a_x=e.a_x, omega_z=e.omega_z,
                v_x_valid=e.v_x_valid and fresh, a_x_valid=e.a_x_valid and fresh,
                omega_z_valid=e.omega_z_valid and fresh, valid=e.valid and fresh,
            )
        if not msg.valid:
            self.invalid_published += 1
        return msg

    def counters(self) -> dict[str, int]:
        c = {f"encoder_{k}": int(v) for k, v in self.driver.counters().items()}
        c.update(
            published=self.motion_pub.published,
            invalid_published=self.invalid_published,
            odometry_resets=self.odometry.resets,
            odometry_rejected=self.odometry.rejected,
        )
        if self.loop is not None:
            c.update(overruns=self.loop.overruns, skipped=self.loop.skipped)
        return c

    def publish_status(self, now: float | None = None) -> AgentStatus:
        now = self._clock() if now is None else now
        counters = self.counters()
        rate = self.loop.stats().rate_hz if self.loop is not None else 0.0
        status = AgentStatus(
            stamp_s=now, agent=f"{ROLE}/{self.cfg.robot_id}", uptime_s=max(0.0, now - self._t_start),
            loop_rate_hz=rate, counters=counters, notes={"encoders": self.driver.name},
        )
        self.status_pub.put(status)
        log.info("status %s", " ".join(f"{k}={v}" for k, v in sorted(counters.items())))
        return status

    def run(self, stop: threading.Event | None = None, duration_s: float | None = None) -> None:
        self.loop = RateLoop(self.cfg.publish_rate_hz, name=f"ugv/{self.cfg.robot_id}")
        self.loop.run(self.step, stop=stop, duration_s=duration_s)


def install_stop_handlers(stop: threading.Event) -> None:
    """SIGINT and SIGTERM (systemd stop) set ``stop`` so the session closes cleanly."""

    def handler(signum, _frame):
        log.info("signal %d: stopping", signum)
        stop.set()

    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, handler)


def main(cfg: UGVAgentConfig, duration_s: float | None = None, stop: threading.Event | None = None) -> int:
    """Run the UGV agent on Zenoh until stopped; returns an ``ExitStatus``."""
    stop = stop or threading.Event()
    try:
        ugv = cfg.ugv()
    except Exception as err:  # noqa: BLE001 - config errors end the run with a message
        log.error("vehicle config: %s", err)
        return ExitStatus.CONFIG_ERROR
    try:
        transport = ZenohTransport(cfg.transport)
    except Exception as err:  # noqa: BLE001 - zenoh raises ZError
        log.error("cannot open the Zenoh session: %s", err)
        return ExitStatus.TRANSPORT_ERROR
    driver = None
    tele = Telemetry(cfg.telemetry, node=f"{ROLE}/{cfg.robot_id}")
    try:
        transport.declare_liveliness(ROLE, cfg.robot_id)
        driver = make_driver(cfg.encoder, transport, cfg.robot_id)
        agent = UGVAgent(cfg, ugv, transport, driver,
                         telemetry=UGVTelemetry(tele, cfg.robot_id, ugv) if tele.enabled else None)
        log.info("UGV agent %s: fleet %s, %s encoders, %.0f Hz", cfg.robot_id, cfg.transport.fleet,
                 driver.name, cfg.publish_rate_hz)
        agent.run(stop=stop, duration_s=duration_s)
        agent.publish_status()
    finally:
        if driver is not None:
            driver.close()
        transport.close()
        tele.close()
    return ExitStatus.OK
