"""``copa sim vehicle`` as a subprocess: a whole flight through the link (arm, takeoff, hold, land,
disarm, each acked), SIGTERM, and bad options ending in one line and exit code 2 / 3."""

import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from common.config import REPO_ROOT
from uav_agent.mavlink import px4

pytestmark = pytest.mark.integration

CONFIG = """
sim_vehicle:
  params:
    COM_DISARM_LAND: 0.3
    MPC_TKO_SPEED: 2.0
"""


def copa(*args) -> list[str]:
    return [sys.executable, "-m", "experiments.cli", *args]


@pytest.mark.slow
def test_a_flight_through_the_cli_vehicle(mh, tmp_path):
    cfg = tmp_path / "mavlink.yaml"
    cfg.write_text(CONFIG)
    port = mh.free_udp_port()
    log = open(tmp_path / "vehicle.log", "w+")
    proc = subprocess.Popen(copa("sim", "vehicle", "--scenario", "scenarios/circle_demo.yaml", "--no-ugv",
                                 "--config", str(cfg), "--mavlink-out", f"127.0.0.1:{port}",
                                 "--mavlink-listen", "127.0.0.1:0", "--duration", "60"),
                            cwd=REPO_ROOT, stdout=log, stderr=subprocess.STDOUT, text=True)
    try:
        with mh.link_to(port) as link:
            hb = link.wait_heartbeat(20.0)  # includes the interpreter's start-up
            assert not hb.armed and hb.mode == px4.POSCTL
            assert link.read_vehicle_params().hover_thrust == pytest.approx(0.4, abs=1e-6)
            r = link.arm()
            assert r.accepted and r.attempts == 1
            assert link.wait_armed(True, 2.5)
            assert link.takeoff(1.0).accepted
            assert link.wait_mode("AUTO.LOITER", 6.0), "takeoff ends in AUTO.LOITER (hold)"
            z = [link.local_position().p_B_in_W[2]]
            time.sleep(0.6)
            z.append(link.local_position().p_B_in_W[2])
            assert np.allclose(z, 1.0, atol=0.15), z
            assert link.land().accepted
            assert link.wait_mode("AUTO.LAND", 2.5)
            assert link.wait_armed(False, 8.0), "landed, then disarmed after COM_DISARM_LAND"
            assert link.local_position().p_B_in_W[2] == pytest.approx(0.0, abs=0.05)
            assert mh.wait_until(lambda: link.landed_state() and link.landed_state().name == "ON_GROUND", 1.0)
            assert link.counters()["bad_crc"] == 0
        t0 = time.monotonic()
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(timeout=5.0) == 0
        assert time.monotonic() - t0 < 2.0
        log.seek(0)
        text = log.read()
        assert "sim vehicle done" in text and "Traceback" not in text
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        log.close()


def test_bad_options_end_in_one_line(tmp_path, capsys):
    """In-process (the parser and run_vehicle as the console script calls them), so no start-up cost."""
    from experiments.cli import main

    base = ["sim", "vehicle", "--scenario", "scenarios/circle_demo.yaml", "--no-ugv"]
    key = tmp_path / "open.key"
    key.write_text("00" * 31 + "01\n")
    key.chmod(0o644)
    cases = [
        (["sim", "vehicle", "--scenario", str(tmp_path / "missing.yaml"), "--no-ugv"], 2, "no such file"),
        (base + ["--duration", "-1"], 2, "--duration"),
        (base + ["--duration", "nan"], 2, "--duration"),
        (base + ["--mavlink-out", "nowhere"], 2, "HOST:PORT"),
        (base + ["--mavlink-listen", "10.1.2.3:14580"], 2, "not loopback"),
        (base + ["--signing-key", str(key), "--duration", "1"], 3, "chmod 600"),
    ]
    saved = {sig: signal.getsignal(sig) for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        for args, code, text in cases:
            try:
                rc = main(args)
            except SystemExit as exit_:  # argparse's own errors
                rc = exit_.code
            err = capsys.readouterr().err
            assert rc == code, (args, err)
            assert text in err and "Traceback" not in err, (args, err)
            assert len([line for line in err.splitlines() if line.startswith("copa")]) <= 1, err
    finally:
        for sig, handler in saved.items():
            signal.signal(sig, handler)
