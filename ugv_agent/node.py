"""The UGV agent: encoders -> odometry -> ``copa/<fleet>/ugv/<id>/motion`` at 50 Hz.

``UGVAgent.step()`` (called by a ``common.rate.RateLoop`` at ``publish_rate_hz``) folds every
new encoder reading into ``DiffDriveOdometry`` and publishes the latest ``UGVMotionEstimate``
(``stamp_s`` = time of its reading; ``seq`` and ``sent_s`` from the publisher). The estimate is
flagged invalid until the odometry is warm and whenever the newest reading is older than
``stale_after_s``. Every ``status_period_s`` it publishes an ``AgentStatus`` on
``copa/<fleet>/ugv/<id>/status`` and logs one line with the same counters (including malformed
encoder payloads, which are counted and dropped, never fatal).

Every reading passes ``ugv_agent.plausibility.EncoderGate`` first (stamp window, rising stamps,
wheel speed and acceleration against the envelope, counter resets re-anchored); the estimate is
also invalid while the encoder input is dead or far below its rate (``InputSet``). Counters:
``encoder_*`` (the driver: readings, malformed, seq gaps ...), ``reading_*`` (the gate),
``odometry_*``, ``published``, ``invalid_published``, ``overruns``.

``main(cfg)`` wires it to Zenoh (TLS + access control from ``transport.security``, identity
``ugv/<robot_id>``) and the configured encoder driver, declares the liveliness token
``copa/<fleet>/alive/ugv/<id>``, and runs until SIGINT/SIGTERM or ``duration_s``
(``common.node``: stop handlers, exit statuses, status reporting). With ``cfg.telemetry`` set
(``--rerun-connect`` / ``--rrd``) it also logs the encoder readings and the published estimates
to Rerun (``ugv_agent.telemetry``; off: no cost).
"""

from __future__ import annotations

import logging
import threading
import time
from typing import Callable

from common.config import UGVConfig
from common.messages import AgentStatus, UGVMotionEstimate
from common.node import ExitStatus, InputSet, StatusReporter
from common.rate import RateLoop
from common.realtime import GcPacer, paced_gc
from common.telemetry import Telemetry
from common.topics import topic
from common.transport import Transport, open_transport
from ugv_agent.config import UGVAgentConfig
from ugv_agent.encoders import EncoderDriver, make_driver
from ugv_agent.odometry import DiffDriveOdometry, MotionEstimate
from ugv_agent.plausibility import EncoderGate
from ugv_agent.telemetry import UGVTelemetry

log = logging.getLogger(__name__)

ROLE = "ugv"
ENCODER_INPUT = "encoder"  # name of the encoder input in the InputSet (counters: encoder_<counter>)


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
        self.inputs = InputSet({ENCODER_INPUT: driver})
        self.gate = EncoderGate(ugv, cfg.plausibility, max_gap_s=cfg.odometry.max_gap_s)
        self.odometry = DiffDriveOdometry(ugv, cfg.odometry)
        self.motion_pub = transport.publisher(topic("ugv_motion"), cfg.robot_id)
        self.status = StatusReporter(
            f"{ROLE}/{cfg.robot_id}", transport.publisher(topic("ugv_status"), cfg.robot_id), cfg.status_period_s,
            self.counters, notes=self.notes, loop_rate_hz=self._loop_rate, clock=wall_clock, logger=log,
        )
        self._clock = wall_clock
        self.loop: RateLoop | None = None
        self.gc: GcPacer | None = None
        self.estimate: MotionEstimate | None = None
        self.invalid_published = 0
        self.gate_resets = 0
        self.telemetry = telemetry

    def step(self) -> None:
        """Fold in new plausible readings, publish the latest estimate; the status when it is due."""
        tele = self.telemetry
        now = self._clock()
        for reading in self.driver.poll():
            result = self.gate.check(reading, now)
            if result.reset:
                self.odometry.reset()
                self.gate_resets += 1
                if tele is not None:
                    tele.text(now, f"encoder counters reset: odometry re-anchored (resets: {self.gate_resets})",
                              "WARN")
            for r in result.readings:
                self.estimate = self.odometry.update(r)
                if tele is not None:
                    tele.reading(r.stamp_s, r.left_ticks, r.right_ticks)
        msg = self._message(now)
        self.motion_pub.put(msg)
        if tele is not None:
            tele.estimate(msg.stamp_s, msg.v_x, msg.a_x, msg.omega_z, msg.valid,
                          msg.v_x_valid, msg.a_x_valid, msg.omega_z_valid)
        self.status.maybe_publish(now)

    def _input_ok(self) -> bool:
        """The encoder input is alive and, once its rate is measurable, not far below nominal."""
        h = self.inputs.health()[ENCODER_INPUT]
        nominal = self.cfg.odometry.sample_rate_hz
        return h.alive and (not h.warm or h.rate_hz >= self.cfg.min_encoder_rate_fraction * nominal)

    def _message(self, now: float) -> UGVMotionEstimate:
        e = self.estimate
        if e is None:
            msg = UGVMotionEstimate(stamp_s=now, v_x=0.0, a_x=0.0, omega_z=0.0, valid=False,
                                    v_x_valid=False, a_x_valid=False, omega_z_valid=False)
        else:
            age = now - e.stamp_s
            fresh = -self.cfg.plausibility.max_stamp_future_s <= age <= self.cfg.stale_after_s and self._input_ok()
            msg = UGVMotionEstimate(
                stamp_s=e.stamp_s, v_x=e.v_x, a_x=e.a_x, omega_z=e.omega_z,
                v_x_valid=e.v_x_valid and fresh, a_x_valid=e.a_x_valid and fresh,
                omega_z_valid=e.omega_z_valid and fresh, valid=e.valid and fresh,
            )
        if not msg.valid:
            self.invalid_published += 1
        return msg

    def counters(self) -> dict[str, int]:
        c = self.inputs.counters()
        c.update({f"reading_{k}": v for k, v in self.gate.counters().items()})
        c.update(
            published=self.motion_pub.published,
            invalid_published=self.invalid_published,
            odometry_resets=self.odometry.resets + self.gate_resets,
            odometry_rejected=self.odometry.rejected,
        )
        if self.loop is not None:
            c.update(overruns=self.loop.overruns, skipped=self.loop.skipped)
        if self.gc is not None:
            c.update(self.gc.counters())
        return c

    def notes(self) -> dict[str, str]:
        return {"encoders": self.driver.name, **{f"input_{k}": v for k, v in self.inputs.notes().items()}}

    def _loop_rate(self) -> float:
        return self.loop.stats().rate_hz if self.loop is not None else 0.0

    def publish_status(self, now: float | None = None) -> AgentStatus:
        return self.status.publish(now)

    def run(self, stop: threading.Event | None = None, duration_s: float | None = None) -> None:
        self.loop = RateLoop(self.cfg.publish_rate_hz, name=f"ugv/{self.cfg.robot_id}")
        with paced_gc(self.cfg.gc) as self.gc:
            self.loop.run(self.step, stop=stop, duration_s=duration_s, after_step=self.gc.after_cycle)


def main(cfg: UGVAgentConfig, duration_s: float | None = None, stop: threading.Event | None = None) -> ExitStatus:
    """Run the UGV agent on Zenoh until ``stop`` is set or ``duration_s`` (s) passes.

    Returns ``ExitStatus.OK``; raises ``ConfigError`` (bad vehicle file, TLS files),
    ``TransportError`` (the session cannot open) or ``DeviceError`` (encoders), which
    ``common.node.run_node`` turns into the exit status.
    """
    stop = stop or threading.Event()
    ugv = cfg.ugv()
    transport = open_transport(cfg.transport, identity=(ROLE, cfg.robot_id))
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
