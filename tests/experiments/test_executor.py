"""The local executors: results, errors, a killed worker's job resubmitted, a fast cancel; the
trial store: rows with arrays round-trip, a torn last line is ignored, fingerprints follow the
config files' contents, the folder lock."""

import json
import math
import os
import signal
import time

import numpy as np
import pytest

from experiments.executor import InlineExecutor, LocalExecutor, open_executor
from experiments.store import OutError, ResultStore, has_results, job_fingerprint, split_row


def _drain(ex, n, timeout_s=60.0):
    done = []
    t_end = time.monotonic() + timeout_s
    while len(done) < n and time.monotonic() < t_end:
        done += ex.poll(0.1)
    return done


@pytest.mark.parametrize("make", [lambda: LocalExecutor(2), InlineExecutor], ids=["pool", "inline"])
def test_values_and_errors_come_back_by_task(make):
    with make() as ex:
        ok = {ex.submit(math.sqrt, x): x for x in (4.0, 9.0, 16.0)}
        bad = ex.submit(math.sqrt, -1.0)
        done = {d.task: d for d in _drain(ex, 4)}
    assert {t: done[t].value for t in ok} == {t: math.sqrt(x) for t, x in ok.items()}
    assert done[bad].value is None and "ValueError: math domain error" in done[bad].error


def test_a_killed_worker_loses_only_its_job_which_runs_again():
    with LocalExecutor(2) as ex:
        tasks = [ex.submit(time.sleep, 0.8) for _ in range(3)]
        t_end = time.monotonic() + 30
        while len(ex.worker_pids()) < 2 and time.monotonic() < t_end:
            ex.poll(0.05)
        time.sleep(0.3)  # both workers are inside a job now
        os.kill(ex.worker_pids()[0], signal.SIGKILL)
        done = _drain(ex, 3)
        assert sorted(d.task for d in done) == sorted(tasks)
        assert all(d.error is None for d in done)
        assert ex.worker_deaths == 1


def test_cancel_kills_long_jobs_at_once():
    ex = LocalExecutor(2)
    for _ in range(2):
        ex.submit(time.sleep, 60.0)
    t_end = time.monotonic() + 30
    while len(ex.worker_pids()) < 2 and time.monotonic() < t_end:
        ex.poll(0.05)
    pids = ex.worker_pids()
    t0 = time.monotonic()
    ex.shutdown(cancel=True)
    assert time.monotonic() - t0 < 2.0
    for pid in pids:
        with pytest.raises(ProcessLookupError):
            os.kill(pid, 0)


def test_open_executor_caps_workers_at_the_jobs():
    ex = open_executor(workers=8, jobs=3)
    assert ex.capacity() == 3
    ex.shutdown()


def test_store_round_trip_torn_line_and_lock(tmp_path):
    row = {"trial": 1, "rmse_m": 0.25, "bad": float("nan"), "uv": np.arange(6, dtype=np.float32).reshape(3, 2),
           "series": {"t": np.linspace(0, 1, 5)}, "events": [{"t_c": 10.0}], "n": np.int64(3)}
    scalars, arrays = split_row(row)
    assert set(arrays) == {"uv", "series/t"} and scalars["n"] == 3
    with ResultStore(tmp_path) as store:
        store.add("copa/0001", "f1", row)
        with pytest.raises(OutError, match="another copa command"):
            ResultStore(tmp_path).open()
    with open(tmp_path / "trials.jsonl", "a") as fh:
        fh.write('{"key": "copa/0002", "job": "f2", "ro')  # a write cut short by a crash
    with ResultStore(tmp_path) as store:
        assert store.keys() == ["copa/0001"] and store.ignored_lines == 1
        back = store.row("copa/0001")
        assert store.finished("copa/0001", "f1") and not store.finished("copa/0001", "other")
    assert back["uv"].dtype == np.float32 and np.array_equal(back["uv"], row["uv"])
    assert np.array_equal(back["series"]["t"], row["series"]["t"])
    assert back["events"] == [{"t_c": 10.0}] and math.isnan(back["bad"]) and back["rmse_m"] == 0.25
    assert has_results(tmp_path) and not has_results(tmp_path / "nothing")
    json.loads((tmp_path / "trials.jsonl").read_text().splitlines()[0])  # whole lines are JSON


def test_fingerprint_follows_job_fields_and_file_contents(tmp_path):
    from experiments.trial import TrialJob, run_job

    cfg = tmp_path / "vehicle.yaml"
    cfg.write_text("quadrotor: {mass_kg: 2.0}\n")
    job = TrialJob("copa", {"seed": 1}, 0, str(cfg))
    a = job_fingerprint(run_job, job, [job.vehicle_path])
    assert a == job_fingerprint(run_job, TrialJob("copa", {"seed": 1}, 0, str(cfg)), [str(cfg)])
    assert a != job_fingerprint(run_job, TrialJob("copa", {"seed": 2}, 0, str(cfg)), [str(cfg)])
    cfg.write_text("quadrotor: {mass_kg: 2.5}\n")
    assert a != job_fingerprint(run_job, job, [job.vehicle_path])


def test_trial_run_refuses_resumes_and_forces(tmp_path, capsys):
    from argparse import Namespace

    from experiments.runner import TrialRun

    args = Namespace(out=tmp_path, workers=1, scheduler=None, resume=False, force=False, argv=["experiment", "x"])
    jobs = [(("k", i),) for i in range(3)]  # dict(job) -> {"k": i}: a real job run in a worker process
    keys = ["a", "b", "c"]
    with TrialRun(args, "x", {"n": 3}) as run:
        assert run.run(dict, jobs, keys, "t") == [{"k": 0}, {"k": 1}, {"k": 2}]
    with pytest.raises(OutError, match="already holds results .3 trials.*--resume.*--force"):
        TrialRun(args, "x", {"n": 3}).__enter__()
    args.resume = True
    with TrialRun(args, "x", {"n": 3}) as run:
        assert run.run(dict, jobs[:2] + [(("k", 9),)], keys, "t") == [{"k": 0}, {"k": 1}, {"k": 9}]
        assert run.kept == 3  # two reused, the changed one ran again
    with pytest.raises(OutError, match=r"none of the 3 trials .*n: 3 -> 4"):
        with TrialRun(args, "x", {"n": 4}) as run:
            run.run(dict, [(("k", 7),)], ["d"], "t")
    args.resume, args.force = False, True
    with TrialRun(args, "x", {"n": 1}) as run:
        assert run.run(dict, [(("k", 5),)], ["a"], "t") == [{"k": 5}]
    assert ResultStore(tmp_path).open().keys() == ["a"]
