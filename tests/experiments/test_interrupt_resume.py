"""No lost work: SIGINT on a running ``copa experiment compare`` stops it within 2 s (workers
included), keeps every finished trial, prints the resume command; ``--resume`` completes it with
the outputs of an uninterrupted run; an --out with results is refused without --force/--resume."""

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


def _env():
    return {**os.environ, "MPLBACKEND": "Agg", "COLUMNS": "120", "PYTHONPATH": str(ROOT)}


def copa(*args, timeout=240):
    return subprocess.run([sys.executable, "-m", "experiments.cli", *args], cwd=ROOT, env=_env(), capture_output=True,
                          text=True, timeout=timeout)


def _lines(path: Path) -> int:
    try:
        return sum(1 for line in path.read_text().splitlines() if line.strip())
    except OSError:
        return 0


def _comparable(row: dict) -> dict:
    """The row without its timings; NaN as a string (NaN != NaN)."""
    return {k: ("NaN" if isinstance(v, float) and v != v else v) for k, v in row.items() if k not in TIMING_KEYS and k != "_arrays"}


def _rows(out: Path) -> dict:
    rows = {}
    for line in (out / "trials.jsonl").read_text().splitlines():
        rec = json.loads(line)
        rows[rec["key"]] = _comparable(rec["row"])
    return rows


def _children(pid: int) -> list[int]:
    out = []
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                stat = (d / "stat").read_text()
            except OSError:
                continue
            if int(stat.rsplit(")", 1)[1].split()[1]) == pid:
                out.append(int(d.name))
    return out


def _cmdline(pid: int) -> str:
    try:
        return Path(f"/proc/{pid}/cmdline").read_text().replace("\0", " ")
    except OSError:
        return ""


def _alive(pid: int) -> bool:
    try:
        return "State:\tZ" not in Path(f"/proc/{pid}/status").read_text()
    except OSError:
        return False


@pytest.mark.slow
def test_sigint_keeps_finished_trials_and_resume_completes_the_run(tmp_path):
    out = tmp_path / "cmp"
    args = ["experiment", "compare", "--trials", "4", "--duration", "3", "--methods", "coni", "--seed", "2",
            "--workers", "2", "--out", str(out)]
    proc = subprocess.Popen([sys.executable, "-m", "experiments.cli", *args], cwd=ROOT, env=_env(),
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        t_end = time.monotonic() + 120
        while _lines(out / "trials.jsonl") < 1 and time.monotonic() < t_end and proc.poll() is None:
            time.sleep(0.05)
        assert proc.poll() is None, "the run ended before it could be interrupted"
        workers = [p for p in _children(proc.pid) if "multiprocessing.spawn" in _cmdline(p)
                   and "resource_tracker" not in _cmdline(p)]
        t0 = time.monotonic()
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=10)
        stop_s = time.monotonic() - t0
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 130
    assert stop_s < 2.0, f"stopped after {stop_s:.2f} s"
    assert workers and not any(_alive(pid) for pid in workers)  # the pool's workers went with it
    kept = _lines(out / "trials.jsonl")
    assert 1 <= kept < 4
    assert f"{kept} of 4 trials finished and kept in {out}" in err
    hint = next(line for line in err.splitlines() if line.startswith("resume with: "))
    assert hint.endswith("--resume") and "--trials 4" in hint

    r = copa(*args)  # refused: the folder holds results
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1 and "--resume" in r.stderr
    r = copa(*args, "--resume")
    assert r.returncode == 0, r.stderr[-2000:]
    assert f"{kept} of 4 trials already in {out}" in r.stdout
    assert _lines(out / "trials.jsonl") == 4  # only the missing ones ran

    resumed_rows, resumed_summary = _rows(out), _summary(out)
    r = copa(*args, "--force")  # start over: the same run, uninterrupted
    assert r.returncode == 0, r.stderr[-2000:]
    assert _lines(out / "trials.jsonl") == 4
    assert _rows(out) == resumed_rows
    assert _summary(out) == resumed_summary


def _summary(out: Path) -> dict:
    s = json.loads((out / "summary.json").read_text())
    assert s.pop("provenance")["argv"][:2] == ["experiment", "compare"]  # how it was made: --resume vs --force
    for k in ("wall_s", "trial_wall_s_sum"):
        s["config"].pop(k)
    for m in s["methods"].values():
        m.pop("controller_ms_p50")
    return s


@pytest.mark.slow
def test_sigterm_on_a_study_and_its_resume_to_the_exact_count(tmp_path):
    import optuna
    from optuna.trial import TrialState

    out = tmp_path / "tune"
    args = ["experiment", "tune", "--method", "coni", "--trials", "3", "--scenarios", "2", "--duration", "3",
            "--workers", "1", "--out", str(out)]
    proc = subprocess.Popen([sys.executable, "-m", "experiments.cli", *args], cwd=ROOT, env=_env(),
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        t_end = time.monotonic() + 120
        while _lines(out / "coni" / "trials.jsonl") < 1 and time.monotonic() < t_end and proc.poll() is None:
            time.sleep(0.05)
        assert proc.poll() is None, "the study ended before it could be stopped"
        t0 = time.monotonic()
        proc.send_signal(signal.SIGTERM)
        _, err = proc.communicate(timeout=10)
        stop_s = time.monotonic() - t0
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 143 and stop_s < 2.0, (proc.returncode, stop_s, err[-1000:])
    assert "stopped by SIGTERM" in err and "--resume" in err
    kept = _lines(out / "coni" / "trials.jsonl")
    storage = f"sqlite:///{out / 'study.db'}"
    before = optuna.load_study(study_name="coni", storage=storage).trials
    assert any(t.state == TrialState.RUNNING for t in before)  # the trial in flight when it stopped
    r = copa(*args, "--resume")
    assert r.returncode == 0, r.stderr[-2000:]
    after = optuna.load_study(study_name="coni", storage=storage).trials
    assert [(t.number, t.state) for t in after] == [(n, TrialState.COMPLETE) for n in range(3)]
    for t in before:  # the interrupted trials were finished with their own parameters
        assert after[t.number].params == t.params
    assert _lines(out / "coni" / "trials.jsonl") == 3 * 2 and kept >= 1  # the kept simulations were not rerun
