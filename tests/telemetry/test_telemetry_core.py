"""common.telemetry: configuration and CLI, the rate gate, the bounded queue, disabled telemetry."""

from __future__ import annotations

import argparse
import contextlib
import io
import subprocess
import sys
import threading
import time

import numpy as np
import pytest

from common import telemetry as T
from common.telemetry import RateLimits, Telemetry, TelemetryConfig, log_scalars


def _parse(*argv: str) -> argparse.Namespace:
    p = argparse.ArgumentParser()
    T.add_cli_arguments(p)
    return p.parse_args(list(argv))


# -- configuration -----------------------------------------------------------------------------


def test_default_config_is_disabled_and_serves_nothing():
    cfg = TelemetryConfig()
    assert not cfg.enabled
    assert cfg.connect is None and cfg.rrd is None and not cfg.spawn


@pytest.mark.parametrize("field, value", [
    ("connect", "http://127.0.0.1:9876/proxy"),  # wrong scheme
    ("connect", "rerun+http://127.0.0.1:9876"),  # no /proxy
    ("rrd", "/no/such/folder/x.rrd"),
    ("rrd", "out.txt"),
    ("time_origin_s", float("inf")),
    ("time_origin_s", float("nan")),
    ("queue_size", 0),
    ("image_jpeg_quality", 0),
    ("recording_id", "has space"),
    ("rates", {"image_hz": 0.0}),
    ("rates", {"series_hz": float("inf")}),
    ("unknown_field", 1),
])
def test_config_rejects_bad_values(field, value):
    with pytest.raises(ValueError):
        TelemetryConfig.model_validate({field: value})


def test_cli_overrides_and_one_line_errors(tmp_path):
    rrd = tmp_path / "a.rrd"
    cfg = T.config_from_cli(_parse("--rerun-connect", "rerun+http://127.0.0.1:9000/proxy", "--rrd", str(rrd),
                                   "--rerun-recording-id", "run1", "--rerun-time-origin", "12.5"),
                            TelemetryConfig(queue_size=64))
    assert cfg.enabled and cfg.connect.endswith(":9000/proxy") and cfg.rrd == str(rrd)
    assert cfg.recording_id == "run1" and cfg.time_origin_s == 12.5 and cfg.queue_size == 64
    assert T.config_from_cli(_parse(), TelemetryConfig(rrd=str(rrd))).rrd == str(rrd)  # no override: base kept
    # a bad value is one argparse error naming the option (checked by the config's own validator)
    for argv, text in ((("--rrd", "/no/such/folder/x.rrd"), "/no/such/folder"), (("--rerun-connect", "tcp://x"), "proxy")):
        p = argparse.ArgumentParser(prog="x")
        T.add_cli_arguments(p)
        with pytest.raises(SystemExit) as exit_:
            with contextlib.redirect_stderr(io.StringIO()) as err:
                p.parse_args(list(argv))
        assert exit_.value.code == 2 and f"argument {argv[0]}: " in err.getvalue() and text in err.getvalue()



def test_recording_id_and_time_origin_from_the_environment(monkeypatch, tmp_path):
    env = T.session_env(recording_id="shared-1", time_origin_s=100.0)
    assert env == {T.ENV_RECORDING_ID: "shared-1", T.ENV_TIME_ORIGIN: "100.0"}
    for k, v in env.items():
        monkeypatch.setenv(k, v)
    tele = Telemetry(TelemetryConfig(rrd=str(tmp_path / "a.rrd")))
    try:
        assert tele.recording_id == "shared-1" and tele.time_origin_s == 100.0
    finally:
        tele.close()
    explicit = Telemetry(TelemetryConfig(rrd=str(tmp_path / "b.rrd"), recording_id="mine", time_origin_s=5.0))
    try:
        assert explicit.recording_id == "mine" and explicit.time_origin_s == 5.0  # the config wins
    finally:
        explicit.close()
    fresh = T.session_env()
    assert fresh[T.ENV_RECORDING_ID] != T.session_env()[T.ENV_RECORDING_ID]
    assert abs(float(fresh[T.ENV_TIME_ORIGIN]) - time.time()) < 60.0


def test_time_origin_defaults_to_the_first_stamp(clean_env, tmp_path):
    tele = Telemetry(TelemetryConfig(rrd=str(tmp_path / "a.rrd")))
    try:
        assert tele.time_origin_s is None
        tele.submit("s", "series", 1234.5, log_scalars, [("a", 1.0)])
        tele.submit("s", "series", 1240.0, log_scalars, [("a", 1.0)])
        assert tele.time_origin_s == 1234.5
    finally:
        tele.close()


# -- the rate gate ------------------------------------------------------------------------------


def _gate(rate_hz: float) -> Telemetry:
    """An enabled Telemetry whose sink is never opened (only ``due`` is exercised)."""
    tele = Telemetry.__new__(Telemetry)
    tele.enabled = True
    tele._periods = {"image": 1.0 / rate_hz}
    tele._last, tele._next = {}, {}
    tele._lock = threading.Lock()
    tele._skipped = 0
    return tele


@pytest.mark.parametrize("input_hz, limit_hz", [(100.0, 10.0), (50.0, 15.0), (30.0, 15.0), (10.0, 15.0)])
def test_rate_gate_holds_the_limit(input_hz, limit_hz):
    gate = _gate(limit_hz)
    n_in = int(20 * input_hz)
    accepted = sum(gate.due("cam", "image", k / input_hz) for k in range(n_in))
    expected = 20 * min(input_hz, limit_hz)
    assert abs(accepted - expected) <= 1, (accepted, expected)
    assert gate._skipped == n_in - accepted


def test_rate_gate_restarts_after_a_gap_and_a_new_run():
    gate = _gate(10.0)
    assert gate.due("s", "image", 0.0) and not gate.due("s", "image", 0.05) and gate.due("s", "image", 0.1)
    assert gate.due("s", "image", 50.0)  # after a gap: at once ...
    assert not gate.due("s", "image", 50.01)  # ... and no burst to catch up
    assert gate.due("s", "image", 3.0)  # time went back (a new run): accepted
    assert not gate.due("s", "image", 3.02) and gate.due("s", "image", 3.1)


def test_streams_are_gated_independently():
    gate = _gate(10.0)
    assert gate.due("a", "image", 0.0) and gate.due("b", "image", 0.0)
    assert not gate.due("a", "image", 0.01) and not gate.due("b", "image", 0.01)


def test_rate_limits_are_periods():
    r = RateLimits(image_hz=12.5)
    assert r.period_s("image") == pytest.approx(0.08)


# -- the bounded queue ------------------------------------------------------------------------


def test_full_queue_drops_and_counts_never_blocks(tmp_path, clean_env):
    release = threading.Event()
    tele = Telemetry(TelemetryConfig(rrd=str(tmp_path / "q.rrd"), queue_size=8, send_blueprint=False))
    tele.connected.wait(30.0)

    def blocker(rec):
        release.wait(30.0)

    try:
        assert tele.enqueue("block", 0.0, blocker)
        time.sleep(0.2)  # the thread takes it and waits
        t0 = time.perf_counter()
        results = [tele.enqueue("s", 0.01 * k, log_scalars, [("a", float(k))]) for k in range(40)]
        elapsed = time.perf_counter() - t0
        st = tele.stats()
        assert sum(results) == 8 and st.dropped_full == 32 and st.dropped_by_stream == {"s": 32}
        assert elapsed < 0.5  # 40 puts on a full queue returned at once (no blocking)
        release.set()
        assert tele.wait_idle(10.0)
        assert tele.stats().logged == 9
    finally:
        release.set()
        tele.close()


def test_a_failing_log_call_is_counted_not_raised(tmp_path, clean_env):
    def broken(rec):
        raise RuntimeError("boom")

    tele = Telemetry(TelemetryConfig(rrd=str(tmp_path / "e.rrd"), send_blueprint=False))
    try:
        tele.enqueue("x", 0.0, broken)
        tele.enqueue("y", 0.0, log_scalars, [("a", 1.0)])
        assert tele.wait_idle(30.0)
        st = tele.stats()
        assert st.errors == 1 and st.logged == 1
    finally:
        tele.close()


def test_strict_mode_raises_on_rejects_normal_mode_counts():
    assert Telemetry(TelemetryConfig()).reject("x") is None  # counted, not raised
    with pytest.raises(ValueError, match="bad shape"):
        Telemetry(TelemetryConfig(), strict=True).reject("bad shape")


# -- disabled ----------------------------------------------------------------------------------


def test_disabled_telemetry_does_nothing_and_never_imports_rerun(subprocess_env):
    code = """
import sys, time
import numpy as np
from common.config import CameraConfig, GimbalConfig, UGVConfig
from common.telemetry import Telemetry, TelemetryConfig
from uav_agent.telemetry import UAVTelemetry
from ugv_agent.telemetry import UGVTelemetry
from sim.telemetry import SimTelemetry
tele = Telemetry(TelemetryConfig())
uav, ugv, sim = UAVTelemetry(tele, CameraConfig(), GimbalConfig()), UGVTelemetry(tele, "ugv1", UGVConfig()), SimTelemetry(tele)
img = np.zeros((480, 640), np.uint8); x = np.zeros(13); x[6] = 1.0; f = np.zeros(20)
n = 20000
t0 = time.perf_counter()
for k in range(n):
    s = k * 0.02
    uav.camera(s, img, {}, (1.0, 2.0)); uav.estimate(s, x); uav.mpc(s, 1.0, 3, "solved"); uav.mode(s, "nominal")
    uav.target_motion(s, 1.0, 0.0, 0.0, f, f, 0.1); ugv.reading(s, k, k); sim.truth(s, x[:3], x[6:10], x[:3], 0.0, x)
per_call_us = (time.perf_counter() - t0) / (7 * n) * 1e6
st = tele.stats()
assert st.submitted == 0 and st.skipped_rate == 0 and tele.pending() == 0, st
assert tele._thread is None
assert "rerun" not in sys.modules, "disabled telemetry imported rerun"
print(f"{per_call_us:.3f}")
"""
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120,
                          env=subprocess_env())
    assert done.returncode == 0, done.stderr
    per_call_us = float(done.stdout.strip().splitlines()[-1])
    assert per_call_us < 20.0  # ~0.2 us measured; a call that did real work would cost >> 20 us


def test_close_returns_when_the_viewer_is_unreachable(clean_env):
    """A gRPC viewer that is not there: submits never block, close() is bounded."""
    tele = Telemetry(TelemetryConfig(connect=T.grpc_url(T.free_port()), flush_timeout_s=1.0))
    t0 = time.perf_counter()
    for k in range(200):
        tele.submit("s", "series", k * 0.02, log_scalars, [("a", float(k))])
    assert time.perf_counter() - t0 < 0.5
    t0 = time.perf_counter()
    tele.close(timeout_s=2.0)
    assert time.perf_counter() - t0 < 4.0


def test_blueprint_builds_for_several_ugvs():
    bp = T.build_blueprint(["ugv1", "ugv2"])
    import rerun.blueprint as rrb

    assert isinstance(bp, rrb.Blueprint)
    np.testing.assert_equal(T.ugv_path("ugv2", "wheels", "left_m_s"), "ugv/ugv2/wheels/left_m_s")


def test_spawn_without_a_display_disables_telemetry_not_the_node(monkeypatch, clean_env, caplog):
    for var in ("DISPLAY", "WAYLAND_DISPLAY"):
        monkeypatch.delenv(var, raising=False)
    tele = Telemetry(TelemetryConfig(spawn=True))
    try:
        assert tele.connected.wait(30.0)
        assert tele.submit("s", "series", 0.0, log_scalars, [("a", 1.0)])
        assert tele.wait_idle(10.0)
        assert tele.stats().logged == 0  # nothing to log to: dropped quietly after one error line
    finally:
        tele.close()
    assert any("cannot open the Rerun sinks" in r.getMessage() for r in caplog.records)
