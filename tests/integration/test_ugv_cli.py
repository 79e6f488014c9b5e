"""The ``copa ugv`` / ``copa sim ugv`` command lines as subprocesses (help, bad config, bounded runs)."""

import subprocess

import pytest

from common.config import REPO_ROOT
from sim.loopback import copa_command, endpoint, free_tcp_port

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
    assert r.returncode == 2 and "not found" in r.stderr


def test_short_runs_exit_cleanly():
    port = free_tcp_port()
    r = copa("ugv", "--config", "ugv.yaml", "--listen", endpoint(port), "--connect", endpoint(free_tcp_port()),
             "--fleet", "clitest", "--duration", "0.5")
    assert r.returncode == 0, r.stderr
    assert "status" in r.stderr and "published=" in r.stderr
    r = copa("sim", "ugv", "--scenario", "scenarios/random.yaml", "--listen", endpoint(free_tcp_port()),
             "--fleet", "clitest", "--duration", "0.5")
    assert r.returncode == 0, r.stderr
    assert "sim ugv done" in r.stderr
