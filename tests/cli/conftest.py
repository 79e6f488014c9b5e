"""``copa_batch(cases)``: run many ``copa`` command lines through ``cli_driver.py`` (one process
each, forked after a single import of the CLI); {id: {"rc", "stderr", "timed_out"}}."""

import json
import subprocess
import sys
from pathlib import Path

import pytest

from common.config import REPO_ROOT

DRIVER = Path(__file__).with_name("cli_driver.py")


def run_batch(cases: dict[str, list[str]], timeout_s: float = 20.0, parallel: int = 2) -> dict:
    job = {"cases": cases, "timeout_s": timeout_s, "parallel": parallel}
    r = subprocess.run([sys.executable, str(DRIVER)], input=json.dumps(job), capture_output=True, text=True,
                       cwd=REPO_ROOT, timeout=170)
    assert r.returncode == 0, r.stderr[-3000:]
    return json.loads(r.stdout)


@pytest.fixture(scope="session")
def copa_batch():
    return run_batch
