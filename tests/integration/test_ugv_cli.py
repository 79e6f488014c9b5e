"""The ``copa ugv`` / ``copa sim ugv`` command lines as subprocesses (help, bad config, bounded runs)."""

import subprocess

import pytest

from common.config import REPO_ROOT
from sim.loopback import copa_command, endpoint, free_tcp_port, make_test_pki

pytestmark = pytest.mark.integration

RUN_TIMEOUT_S = 30.0


def copa(*args):
    return subprocess.run(copa_command() + list(args), cwd=REPO_ROOT, capture_output=True, text=True,
                          timeout=RUN_TIMEOUT_S)


def test_help():
    for args in (["ugv", "--help"], ["sim", "ugv", "--help"], ["sim", "--help"]):
        r = copa(*args)
        assert r.returncode == 0 and "usage: copa" in r.stdout, args


def test_bad_config_names_the_problem(tmp_path):
    bad = tmp_path / "ugv.yaml"
    bad.write_text("robot_id: ugv1\npublish_rat_hz: 50\n")
    r = copa("ugv", "--config", str(bad))
    assert r.returncode == 2 and "publish_rat_hz" in r.stderr
    r = copa("ugv", "--config", str(tmp_path / "missing.yaml"))
    assert r.returncode == 2 and "no such file" in r.stderr and "--config" in r.stderr


def test_short_runs_exit_cleanly(tmp_path):
    pki = str(make_test_pki(tmp_path / "pki", "clitest"))
    port = free_tcp_port()
    r = copa("ugv", "--config", "ugv.yaml", "--listen", endpoint(port), "--connect", endpoint(free_tcp_port()),
             "--fleet", "clitest", "--pki", pki, "--duration", "0.5")
    assert r.returncode == 0, r.stderr
    assert "status" in r.stderr and "published=" in r.stderr and "TLS+mTLS+ACL" in r.stderr
    r = copa("sim", "ugv", "--scenario", "scenarios/random.yaml", "--listen", endpoint(free_tcp_port()),
             "--fleet", "clitest", "--pki", pki, "--duration", "0.5")
    assert r.returncode == 0, r.stderr
    assert "sim ugv done" in r.stderr


def test_missing_certificates_are_one_line_config_errors(tmp_path):
    r = copa("ugv", "--config", "ugv.yaml", "--pki", str(tmp_path), "--duration", "0.5")
    assert r.returncode == 2 and "Traceback" not in r.stderr
    assert "transport.security.ca_certificate" in r.stderr and len(r.stderr.strip().splitlines()) == 1


def test_wait_subscriber_honours_sigterm_at_once(tmp_path):
    """`copa sim ugv --wait-subscriber 60` with nobody subscribing ends within 2 s of SIGTERM."""
    import signal
    import time

    pki = str(make_test_pki(tmp_path / "pki", "clitest"))
    proc = subprocess.Popen(copa_command() + ["sim", "ugv", "--scenario", "scenarios/random.yaml", "--listen",
                                              endpoint(free_tcp_port()), "--fleet", "clitest", "--pki", pki,
                                              "--wait-subscriber", "60"],
                            cwd=REPO_ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        deadline = time.monotonic() + RUN_TIMEOUT_S
        lines = []
        while time.monotonic() < deadline:  # until its session is open (it logs the zenoh line)
            line = proc.stdout.readline()
            lines.append(line)
            if "zenoh peer session" in line or not line:
                break
        assert proc.poll() is None, "".join(lines)
        t0 = time.monotonic()
        proc.send_signal(signal.SIGTERM)
        rc = proc.wait(timeout=10)
        assert rc == 0 and time.monotonic() - t0 < 2.0
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(timeout=10)
        proc.stdout.close()
