"""The simulated UGV on the wire: ``copa sim ugv --scenario FILE``.

Runs ``sim.ugv.UGVPlant`` in real time under the scenario's UGV commands, reads
``sim.ugv.WheelEncoders`` at ``SimConfig.rates.ugv_motion_hz`` and publishes, per reading:

- ``WheelEncoderTicks`` on ``copa/<fleet>/ugv/<id>/encoders`` (what a UGV agent's sim driver
  consumes, exactly like a real encoder board's lines);
- ``SimUGVTruth`` on ``copa/<fleet>/sim/ugv/<id>/truth`` (truth v_x, a_x, omega_z and pose, for
  tests and plots; agents never read it).

Both carry the same ``stamp_s = t0 + t_sim`` (s, wall clock; t0 = the wall-clock start less one
read period, so a reading's stamp is the wall time it is published at), so a reading's stamp is
its exact sampling time and estimates can be matched to truth by stamp. The
plant steps ``physics_dt_s`` (``SimConfig.rates``), the encoders are read every
``1 / ugv_motion_hz``. A ``RateLoop`` keeps the reads in real time (overruns are counted; if
the process falls behind, simulated time slows rather than jumps, and stamps stay consistent).

``state_at(stamp_s)`` is the UGV's truth at any wall-clock stamp, not only at a reading: a host
that renders the UAV's camera between two readings (``sim.vehicle``) pairs the UAV of that
instant with the UGV of the same instant, as the in-process closed loop does.
"""

from __future__ import annotations

import bisect
import collections
import copy
import logging
import math
import threading
import time
from typing import Callable

from common.config import VehicleConfig
from common.messages import SimUGVTruth, WheelEncoderTicks
from common.node import ExitStatus
from common.rate import RateLoop
from common.topics import topic
from common.transport import Transport
from sim.config import SimConfig
from sim.scenario import Scenario, initial_state, ugv_command_at
from sim.ugv import UGVPlant, UGVState, WheelEncoders

log = logging.getLogger(__name__)

ROLE = "sim_ugv"
MAX_CATCH_UP_S = 0.5  # after a longer stall the stamps are re-anchored instead of caught up
DUE_EPS = 1e-3  # fraction of a period: a reading due within it counts as due now
HISTORY_S = MAX_CATCH_UP_S  # plant states kept for ``state_at`` a little in the past (s)
TIME_EPS_S = 1e-6  # s: wall-clock stamps (~1.8e9 s as doubles) resolve ~0.24 us


class SimUGVNode:
    """One simulated UGV. ``step()`` advances one encoder period and publishes."""

    def __init__(
        self,
        scenario: Scenario,
        vehicle: VehicleConfig,
        sim_cfg: SimConfig,
        transport: Transport,
        robot_id: str,
        wall_clock: Callable[[], float] = time.time,
    ):
        self.scenario = scenario
        self.sim_cfg = sim_cfg
        rates = sim_cfg.rates
        self.read_period_s = 1.0 / rates.ugv_motion_hz
        substeps = self.read_period_s / rates.physics_dt_s
        if abs(substeps - round(substeps)) > 1e-6 or round(substeps) < 1:
            raise ValueError(
                f"physics_dt_s {rates.physics_dt_s} must divide the encoder period {self.read_period_s} s"
            )
        self.substeps = int(round(substeps))
        self.physics_dt_s = rates.physics_dt_s
        streams = scenario.streams()
        init = initial_state(scenario, vehicle)
        self.plant = UGVPlant(vehicle.ugv, init.ugv_position_m, init.ugv_yaw_rad, v0_m_s=init.ugv_speed_m_s,
                              lateral_accel_limit_m_s2=scenario.ugv_motion.lateral_accel_limit_m_s2)
        self.encoders = WheelEncoders(vehicle.ugv, sim_cfg.encoders, streams["encoders"])
        self.schedule = scenario.ugv_schedule()
        self.ticks_pub = transport.publisher(topic("ugv_encoders"), robot_id)
        self.truth_pub = transport.publisher(topic("sim_ugv_truth"), robot_id)
        self._wall = wall_clock
        self.t0_wall_s = wall_clock()  # reset when run() starts
        self.reads = 0
        self.reanchored = 0
        self.loop: RateLoop | None = None
        self.release_t_s: float | None = 0.0  # simulated time the scenario's commands start at; None: held
        # the plant's state after each substep (``state_at``): times ascending, on the substep grid
        self._history: collections.deque[UGVState] = collections.deque(
            [self.plant.state], maxlen=max(2, int(math.ceil(HISTORY_S / self.physics_dt_s)) + 1))
        self.state_requests = collections.Counter({"predicted": 0, "past": 0, "too_old": 0})

    def hold(self) -> None:
        """Keep the UGV at rest (its encoders still publish) until ``release``."""
        self.release_t_s = None

    def release(self) -> None:
        """Start the scenario's command schedule now (its t = 0 is this simulated time)."""
        if self.release_t_s is None:
            self.release_t_s = self.t_sim_s

    @property
    def t_sim_s(self) -> float:
        return self.plant.state.t_s

    def step(self) -> bool:
        """One encoder period: plant substeps, one reading, publish. False once the scenario ends
        (its duration after the release)."""
        t0 = self.release_t_s
        if t0 is not None and self.t_sim_s - t0 >= self.scenario.duration_s - 1e-9:
            return False
        for _ in range(self.substeps):
            self._history.append(self._substep(self.plant, self.physics_dt_s))
        s = self.plant.state
        r = self.encoders.read(s, self.read_period_s)
        stamp = self.t0_wall_s + r.stamp_s
        self.ticks_pub.put(WheelEncoderTicks(stamp_s=stamp, left_ticks=r.left_ticks, right_ticks=r.right_ticks))
        cmd = self.plant.command
        self.truth_pub.put(
            SimUGVTruth(
                stamp_s=stamp, t_sim_s=s.t_s, p_N_in_W=tuple(float(x) for x in s.p_N_in_W), yaw_rad=s.yaw_rad,
                v_x=s.v_x, a_x=s.a_x, omega_z=s.omega_z, speed_cmd_m_s=cmd[0], yaw_rate_cmd_rad_s=cmd[1],
            )
        )
        self.reads += 1
        return True

    def _substep(self, plant: UGVPlant, dt_s: float) -> UGVState:
        """Step ``plant`` by dt_s under the scenario's command at its time (at rest while held and
        before the release)."""
        t0, t = self.release_t_s, plant.state.t_s
        released = t0 is not None and t >= t0 - TIME_EPS_S
        plant.set_command(*(ugv_command_at(self.schedule, t - t0) if released else (0.0, 0.0)))
        return plant.step(dt_s)

    def state_at(self, stamp_s: float) -> UGVState:
        """The UGV's truth at wall-clock ``stamp_s`` (s). After the plant's time: the plant stepped
        on to it on a copy (deterministic under the schedule: the state it will reach; at most
        ``HISTORY_S`` ahead); before: stepped on from the recorded substep before it (the oldest
        state kept when earlier still). The plant itself does not move."""
        t = stamp_s - self.t0_wall_s
        base = self._history[-1]
        if t < base.t_s - TIME_EPS_S:
            self.state_requests["past"] += 1
            i = bisect.bisect_right(self._history, t + TIME_EPS_S, key=lambda st: st.t_s) - 1
            if i < 0:
                self.state_requests["too_old"] += 1
                return self._history[0]
            base = self._history[i]
        elif t > base.t_s + TIME_EPS_S:
            self.state_requests["predicted"] += 1
        t = min(t, base.t_s + HISTORY_S)
        if t - base.t_s <= TIME_EPS_S:
            return base
        plant = copy.copy(self.plant)
        plant.state = base
        while t - plant.state.t_s > TIME_EPS_S:
            self._substep(plant, min(self.physics_dt_s, t - plant.state.t_s))
        return plant.state

    def wait_for_subscriber(self, timeout_s: float, stop: threading.Event | None = None) -> bool:
        """Hold simulated time at 0 until someone subscribes to the encoder ticks (at most
        ``timeout_s`` s; ``stop`` ends the wait at once)."""
        ok = self.ticks_pub.wait_for_subscribers(timeout_s, stop=stop)
        if not ok and not (stop is not None and stop.is_set()):
            log.warning("no encoder subscriber after %.1f s: starting anyway", timeout_s)
        return ok

    def _tick(self) -> bool:
        """Publish every reading due by now (t0 + k T <= wall): one per period normally; after a
        stall, the missed ones in a burst with their own stamps (up to ``MAX_CATCH_UP_S``; beyond
        that the schedule is re-anchored and the stamps jump, which the agent sees as a gap)."""
        due = math.floor((self._wall() - self.t0_wall_s) / self.read_period_s + DUE_EPS)
        behind = due - self.reads
        limit = max(1, int(MAX_CATCH_UP_S / self.read_period_s))
        if behind > limit:
            self.t0_wall_s += (behind - 1) * self.read_period_s
            self.reanchored += 1
            log.warning("sim ugv fell %.2f s behind real time: re-anchored the stamps", behind * self.read_period_s)
            behind = 1
        for _ in range(behind):
            if not self.step():
                return False
        return True

    def start_real_time(self) -> None:
        """Anchor simulated time 0 to now, as ``run()`` does (for a host running its own loop)."""
        if self.reads == 0:  # reading k (t_sim = k T) is due at wall start + (k - 1) T: its stamp
            self.t0_wall_s = self._wall() - self.read_period_s

    def tick(self) -> bool:
        """Publish every reading due by now (``_tick``), for a host calling at >= the read rate
        after ``start_real_time()``; False once the scenario has ended."""
        return self._tick()

    def run(self, stop: threading.Event | None = None, duration_s: float | None = None) -> None:
        """Real time until the scenario ends, ``duration_s`` (s, wall) passes or ``stop`` is set."""
        self.start_real_time()
        self.loop = RateLoop(1.0 / self.read_period_s, name="sim/ugv")
        stats = self.loop.run(self._tick, stop=stop, duration_s=duration_s)
        log.info("sim ugv done: %d reads, t_sim %.2f s, %d overruns, %d re-anchors", self.reads, self.t_sim_s,
                 stats.overruns, self.reanchored)


def main(
    scenario: Scenario,
    vehicle: VehicleConfig,
    sim_cfg: SimConfig,
    transport: Transport,
    robot_id: str,
    duration_s: float | None = None,
    stop: threading.Event | None = None,
    wait_subscriber_s: float = 0.0,
) -> ExitStatus:
    """Run one simulated UGV on an open transport (the caller closes it); returns
    ``ExitStatus.OK`` (scenario over, ``duration_s`` passed or ``stop`` set).
    wait_subscriber_s > 0: first wait (at most that long, s) for an encoder subscriber, so that
    simulated time 0 is seen by the agent (deterministic runs); ``stop`` ends that wait too."""
    stop = stop if stop is not None else threading.Event()
    transport.declare_liveliness(ROLE, robot_id)
    node = SimUGVNode(scenario, vehicle, sim_cfg, transport, robot_id)
    if wait_subscriber_s > 0:
        node.wait_for_subscriber(wait_subscriber_s, stop=stop)
        if stop.is_set():
            log.info("sim ugv stopped while waiting for a subscriber")
            return ExitStatus.OK
    log.info("sim ugv %s: scenario %s (%.0f s), encoders at %.0f Hz", robot_id, scenario.name,
             scenario.duration_s, 1.0 / node.read_period_s)
    node.run(stop=stop, duration_s=duration_s)
    return ExitStatus.OK
