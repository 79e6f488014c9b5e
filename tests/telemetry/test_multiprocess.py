"""Three processes, one recording: each writes its own .rrd and merge_recordings makes one file;
and live, to a real ``rerun --serve-grpc --bind 127.0.0.1`` on a free port."""

from __future__ import annotations

import subprocess
import time

import pytest

from common import telemetry as T
from common.telemetry import merge_recordings, session_env, start_rerun_server, stop_process

NODES = ("uav", "ugv", "sim")


def _run_three(synthetic_cmd, subprocess_env, env_extra, args_of) -> None:
    env = subprocess_env(env_extra)
    procs = [subprocess.Popen(synthetic_cmd(n, "--duration", 2, *args_of(n)), env=env,
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True) for n in NODES]
    for n, p in zip(NODES, procs):
        out, err = p.communicate(timeout=120)
        assert p.returncode == 0, f"{n}: {out} {err[-2000:]}"


def test_three_processes_merge_into_one_recording(tmp_path, synthetic_cmd, subprocess_env, read_rrd):
    env = session_env(time_origin_s=0.0)
    files = {n: tmp_path / f"{n}.rrd" for n in NODES}
    _run_three(synthetic_cmd, subprocess_env, env, lambda n: ["--rrd", files[n]])
    out = merge_recordings(files.values(), tmp_path / "run.rrd")  # also runs `rerun rrd verify`
    rrd = read_rrd(out)
    assert [(r.application_id, r.recording_id) for r in rrd.recordings] == [("copa", env[T.ENV_RECORDING_ID])]
    prefixes = {e.split("/")[0] for e in rrd.entities()} - {"__properties"}
    assert prefixes == {"uav", "ugv", "sim"}
    for n in NODES:  # nothing lost in the merge
        alone = read_rrd(files[n])
        for entity, rows in alone.rows.items():
            assert rrd.rows[entity] == rows, entity
    assert rrd.rows[T.UAV_IMAGE] > 0 and rrd.rows["ugv/ugv1/wheels/left_m_s"] > 0 and rrd.rows[T.SIM_IN_N_UAV] > 0


def test_merge_refuses_files_of_different_recordings(tmp_path, synthetic_cmd, subprocess_env):
    for n in ("ugv", "sim"):
        done = subprocess.run(synthetic_cmd(n, "--duration", 0.5, "--rrd", tmp_path / f"{n}.rrd",
                                            "--rerun-recording-id", f"id-{n}"),
                              env=subprocess_env(), capture_output=True, text=True, timeout=120)
        assert done.returncode == 0, done.stderr
    with pytest.raises(ValueError, match="different recordings"):
        merge_recordings([tmp_path / "ugv.rrd", tmp_path / "sim.rrd"], tmp_path / "out.rrd")
    with pytest.raises(ValueError, match="not a file"):
        merge_recordings([tmp_path / "missing.rrd"], tmp_path / "out.rrd")
    assert not (tmp_path / "out.rrd").exists()


@pytest.mark.filterwarnings("ignore:RRD file has no footer")  # `rerun --save` writes none
def test_live_to_a_loopback_grpc_server(tmp_path, synthetic_cmd, subprocess_env, read_rrd):
    """``--rerun-connect`` against a real ``rerun --serve-grpc --bind 127.0.0.1`` (headless; it
    saves what it receives, which is how we see that all three streams arrived as one)."""
    saved = tmp_path / "received.rrd"
    server, url = start_rerun_server(save=saved, timeout_s=30.0)
    try:
        host_port = url.split("//")[1].split("/")[0]
        assert host_port.startswith("127.0.0.1:")
        env = session_env(time_origin_s=0.0)
        t0 = time.monotonic()
        _run_three(synthetic_cmd, subprocess_env, env, lambda n: ["--rerun-connect", url, "--pace"])
        assert time.monotonic() - t0 < 60.0
    finally:
        assert stop_process(server, timeout_s=20.0) is not None
    rrd = read_rrd(saved)
    assert {r.recording_id for r in rrd.recordings} == {env[T.ENV_RECORDING_ID]}
    prefixes = {e.split("/")[0] for e in rrd.entities()} - {"__properties"}
    assert prefixes == {"uav", "ugv", "sim"}
    assert rrd.rows[f"{T.UAV_SERIES_IMAGE}/u_I_px"] == 100  # 2 s at 50 Hz, nothing dropped on the way
