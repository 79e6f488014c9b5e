"""The ``forged-publisher`` fault: ``python -m experiments.faults.forge ...`` (started by the demo).

Two attackers publish for the fleet while their window lasts (wall-clock ``--start-wall`` to
``--end-wall``): one with a certificate from a foreign CA under the UGV's own name (``ugv/ugv1``:
its TLS handshake must fail), one with the fleet's certificate of another robot (``ugv/ugv2``: it
connects, but the receivers' access control must drop what it puts under ``ugv/ugv1`` and the
UAV's command key). Each publishes UGV motion (v_x = ``FORGED_V_X`` m/s, omega_z =
``FORGED_OMEGA_Z`` rad/s, stamped now, at 50 Hz) and a UAV land command (2 Hz). The start and end
(with what each attacker saw: whether any subscriber matched) go to ``--events`` as JSON lines.
"""

from __future__ import annotations

import argparse
import time

from common.cliargs import bounded, zenoh_endpoint
from common.messages import UAVCommand, UGVMotionEstimate
from common.security import Identity
from common.topics import topic
from uav_agent.fault_injection import EventLog

FORGED_V_X = 2.5
FORGED_OMEGA_Z = 0.777
MOTION_PERIOD_S = 0.02
COMMAND_PERIOD_S = 0.5
wall_time = bounded(float, 0.0, 1e10, name="wall-clock time (s)")


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m experiments.faults.forge", description=__doc__.split("\n\n")[0])
    p.add_argument("--fleet", required=True, help="the fleet attacked")
    p.add_argument("--connect", type=zenoh_endpoint, action="append", required=True, help="an agent's endpoint")
    p.add_argument("--pki", required=True, help="the fleet's PKI (its ugv/ugv2 certificate is used)")
    p.add_argument("--foreign-pki", required=True, help="a foreign CA's PKI with a ugv/ugv1 certificate")
    p.add_argument("--start-wall", type=wall_time, required=True, help="publish from (wall clock, s)")
    p.add_argument("--end-wall", type=wall_time, required=True, help="... until (wall clock, s)")
    p.add_argument("--events", required=True, help="JSON-lines log of the window")
    p.add_argument("--start-s", type=bounded(float, 0.0, 1e6), default=0.0, help="the planned start (for the log)")
    p.add_argument("--duration-s", type=bounded(float, 0.0, 1e6), default=0.0, help="the planned duration (log)")
    p.add_argument("--ugv", default="ugv1", help="the UGV impersonated (default ugv1)")
    p.add_argument("--uav", default="uav1", help="the UAV commanded (default uav1)")
    args = p.parse_args(argv)

    from common.transport import ZenohTransport
    from sim.loopback import secure_config

    log = EventLog(args.events)
    attackers = {"foreign_ca": (args.foreign_pki, Identity("ugv", args.ugv)),
                 "other_robot": (args.pki, Identity("ugv", "ugv2"))}
    sessions, pubs = {}, {}
    try:
        for name, (pki, ident) in attackers.items():
            t = ZenohTransport(secure_config(args.fleet, pki, ident, connect=list(args.connect)))
            sessions[name] = t
            pubs[name] = (t.publisher(topic("ugv_motion"), args.ugv), t.publisher(topic("uav_command"), args.uav))
        while time.time() < args.start_wall:
            time.sleep(0.005)
        matched = {n: [m.has_subscribers(), c.has_subscribers()] for n, (m, c) in pubs.items()}
        log.write("forged-publisher", "start", time.time(), start_s=args.start_s, duration_s=args.duration_s,
                  matched=matched)
        n_motion = n_cmd = 0
        next_cmd = 0.0
        while time.time() < args.end_wall:
            now = time.time()
            for motion, cmd in pubs.values():
                motion.put(UGVMotionEstimate(stamp_s=now, v_x=FORGED_V_X, a_x=0.0, omega_z=FORGED_OMEGA_Z))
                n_motion += 1
                if now >= next_cmd:
                    cmd.put(UAVCommand(stamp_s=now, command="land", reason="forged"))
                    n_cmd += 1
            if now >= next_cmd:
                next_cmd = now + COMMAND_PERIOD_S
            time.sleep(MOTION_PERIOD_S)
        log.write("forged-publisher", "end", time.time(), motion_sent=n_motion, commands_sent=n_cmd)
        return 0
    finally:
        for t in sessions.values():
            t.close()


if __name__ == "__main__":
    raise SystemExit(main())
