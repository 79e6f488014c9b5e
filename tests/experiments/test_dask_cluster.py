"""A real Dask cluster on loopback: a ``dask scheduler`` and two ``dask worker --nthreads 1``
processes on 127.0.0.1, started and ended here. A two-trial compare through it gives the local
pool's rows, even with one worker killed mid-run; a three-trial study through it gives the local
study's losses."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
TIMING_KEYS = {"wall_s", "controller_ms_p50", "controller_ms_p99", "plant_ms_mean"}
START_TIMEOUT_S = 90.0

pytestmark = [pytest.mark.slow, pytest.mark.integration]


def _env():
    return {**os.environ, "MPLBACKEND": "Agg", "COLUMNS": "120", "PYTHONPATH": str(ROOT), "OMP_NUM_THREADS": "1",
            "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}


def copa(*args, timeout=300):
    return subprocess.run([sys.executable, "-m", "experiments.cli", *args], cwd=ROOT, env=_env(), capture_output=True,
                          text=True, timeout=timeout)


def _stop(procs):
    for p in procs:
        if p.poll() is None:
            p.terminate()
    t_end = time.monotonic() + 10
    for p in procs:
        try:
            p.wait(timeout=max(0.1, t_end - time.monotonic()))
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait()


@pytest.fixture
def cluster(tmp_path):
    """(scheduler address, [worker processes]); everything is ended afterwards, whatever happened."""
    from distributed import Client

    env = _env()
    sched_file = tmp_path / "scheduler.json"
    logs = tmp_path / "logs"
    logs.mkdir()
    procs = []
    try:
        procs.append(subprocess.Popen(
            [sys.executable, "-m", "dask", "scheduler", "--host", "127.0.0.1", "--port", "0", "--no-dashboard",
             "--scheduler-file", str(sched_file)],
            cwd=ROOT, env=env, stdout=subprocess.DEVNULL, stderr=open(logs / "scheduler.log", "w")))
        t_end = time.monotonic() + START_TIMEOUT_S
        address = None
        while address is None and time.monotonic() < t_end:
            try:
                address = json.loads(sched_file.read_text())["address"]
            except (OSError, ValueError, KeyError):
                time.sleep(0.1)
        assert address and address.startswith("tcp://127.0.0.1:"), (logs / "scheduler.log").read_text()
        workers = []
        for i in range(2):
            workers.append(subprocess.Popen(
                [sys.executable, "-m", "dask", "worker", address, "--nthreads", "1", "--no-nanny", "--host", "127.0.0.1",
                 "--no-dashboard", "--name", f"w{i}", "--memory-limit", "0", "--death-timeout", "60",
                 "--local-directory", str(tmp_path / f"w{i}")],
                cwd=ROOT, env=env, stdout=subprocess.DEVNULL, stderr=open(logs / f"w{i}.log", "w")))
        procs += workers
        with Client(address, timeout=30) as client:
            client.wait_for_workers(2, timeout=START_TIMEOUT_S)
        yield address, workers
    finally:
        _stop(list(reversed(procs)))


def _comparable(row: dict) -> dict:
    """The row without its timings; NaN as a string (NaN != NaN)."""
    return {k: ("NaN" if isinstance(v, float) and v != v else v) for k, v in row.items() if k not in TIMING_KEYS and k != "_arrays"}


def _rows(out: Path) -> dict:
    rows = {}
    for line in (out / "trials.jsonl").read_text().splitlines():
        rec = json.loads(line)
        rows[rec["key"]] = _comparable(rec["row"])
    return rows


def _local_rows(args: list[str]) -> dict:
    """The same jobs on the local process pool, in this process's executor."""
    from experiments.cli import build_parser
    from experiments.compare import build_jobs, job_key
    from experiments.runner import run_parallel
    from experiments.store import split_row
    from experiments.trial import run_job

    a = build_parser().parse_args(args)
    jobs = build_jobs(a)
    rows = run_parallel(run_job, jobs, 2, "local reference")
    out = {}
    for job, row in zip(jobs, rows):
        scalars, _ = split_row(row)
        out[job_key(job)] = _comparable(json.loads(json.dumps(scalars)))
    return out


def test_compare_and_study_on_a_loopback_cluster_match_the_local_pool(cluster, tmp_path):
    address, workers = cluster
    out = tmp_path / "cmp"
    args = ["experiment", "compare", "--trials", "2", "--duration", "2", "--methods", "copa,coni", "--seed", "4",
            "--out", str(out)]
    proc = subprocess.Popen([sys.executable, "-m", "experiments.cli", *args, "--scheduler", address], cwd=ROOT,
                            env=_env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        t_end = time.monotonic() + 120
        while time.monotonic() < t_end and proc.poll() is None:
            if (out / "trials.jsonl").exists() and (out / "trials.jsonl").read_text().strip():
                break
            time.sleep(0.05)
        assert proc.poll() is None, proc.communicate()[1][-2000:]
        workers[0].send_signal(signal.SIGKILL)  # a worker lost mid-run: its running trial goes elsewhere
        o, e = proc.communicate(timeout=180)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 0, e[-3000:]
    assert workers[0].wait(timeout=10) == -signal.SIGKILL
    assert "on Dask cluster tcp://127.0.0.1:" in o
    rows = _rows(out)
    assert sorted(rows) == ["coni/0000", "coni/0001", "copa/0000", "copa/0001"]
    assert rows == _local_rows(args)

    # a three-trial study on the remaining worker gives the local pool's losses
    import optuna

    study_args = ["experiment", "tune", "--method", "coni", "--trials", "3", "--scenarios", "1", "--duration", "1"]
    r = copa(*study_args, "--scheduler", address, "--out", str(tmp_path / "tune_dask"))
    assert r.returncode == 0, r.stderr[-3000:]
    r = copa(*study_args, "--workers", "1", "--out", str(tmp_path / "tune_local"))
    assert r.returncode == 0, r.stderr[-3000:]
    values = [[(t.number, t.params, t.value) for t in
               optuna.load_study(study_name="coni", storage=f"sqlite:///{tmp_path / d / 'study.db'}").trials]
              for d in ("tune_dask", "tune_local")]
    assert len(values[0]) == 3 and values[0] == values[1]
