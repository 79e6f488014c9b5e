"""common.node: exit statuses, stop handlers, run_node's error mapping, the InputSet view over
several inputs (common.health), the status reporter; stop-aware waits of the transport."""

import logging
import os
import signal
import threading
import time

import pytest

from common.config import ConfigError
from common.health import InputHealth, StreamMonitor
from common.messages import UGVMotionEstimate
from common.node import (
    DeviceError,
    ExitStatus,
    InputSet,
    StatusReporter,
    TransportError,
    install_stop_handlers,
    one_line,
    run_node,
)
from common.topics import topic
from common.transport import InMemoryBus, InMemoryTransport

WALL = 1.7e9


class Clock:
    def __init__(self, t):
        self.t = t

    def __call__(self):
        return self.t


def test_exit_statuses_are_the_documented_codes():
    assert [(s.name, int(s)) for s in ExitStatus] == [
        ("OK", 0), ("FAILURE", 1), ("CONFIG_ERROR", 2), ("TRANSPORT_ERROR", 3), ("DEVICE_ERROR", 4), ("FAILSAFE", 5)]


@pytest.fixture
def restore_signals():
    saved = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
    yield
    for s, h in saved.items():
        signal.signal(s, h)


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_a_signal_sets_the_stop_event_and_a_second_one_raises(sig, restore_signals):
    stop = install_stop_handlers()
    assert not stop.is_set()
    os.kill(os.getpid(), sig)
    assert stop.wait(1.0)
    with pytest.raises(KeyboardInterrupt if sig == signal.SIGINT else SystemExit):
        os.kill(os.getpid(), sig)
        time.sleep(0.5)  # the handler runs in the main thread between bytecodes


def test_handlers_outside_the_main_thread_just_return_the_event():
    got = []
    t = threading.Thread(target=lambda: got.append(install_stop_handlers()))
    t.start()
    t.join(5)
    assert isinstance(got[0], threading.Event)


@pytest.mark.parametrize("exc, status", [
    (ConfigError("invalid configuration in x.yaml:\n  field 'a': bad\n  field 'b': worse"), ExitStatus.CONFIG_ERROR),
    (ValueError("fleet 'a/b' must match"), ExitStatus.CONFIG_ERROR),
    (TransportError("cannot open the Zenoh session: address in use"), ExitStatus.TRANSPORT_ERROR),
    (DeviceError("no heartbeat from udpin:127.0.0.1:14540 in 5 s"), ExitStatus.DEVICE_ERROR),
])
def test_run_node_turns_known_failures_into_one_line_and_their_status(exc, status, capsys, restore_signals):
    def body(stop):
        raise exc

    assert run_node("copa test", body) == status
    err = capsys.readouterr().err
    assert err.startswith("copa test: ") and len(err.strip().splitlines()) == 1 and "Traceback" not in err


def test_run_node_logs_a_bug_with_its_traceback(caplog, restore_signals):
    with caplog.at_level(logging.ERROR, logger="common.node"):
        assert run_node("copa test", lambda stop: 1 / 0) == ExitStatus.FAILURE
    assert "ZeroDivisionError" in caplog.text
    assert run_node("copa test", lambda stop: ExitStatus.OK) == 0


def test_one_line_joins_config_errors():
    assert one_line("invalid configuration in f:\n  field 'a': x\n  field 'b': y") == \
        "invalid configuration in f: field 'a': x; field 'b': y"


def test_input_set_views_the_health_of_several_inputs():
    clock = Clock(100.0)
    wall = Clock(WALL)
    bus = InMemoryBus()
    a, b = (InMemoryTransport(bus, fleet="f", clock=clock, wall_clock=wall) for _ in range(2))
    motion = b.subscribe(topic("ugv_motion"), "u1")
    status = b.subscribe(topic("ugv_status"), "u1")
    serial = StreamMonitor(50.0, clock=clock)

    class Board:  # any object with health() and counters()
        def health(self, now=None):
            return serial.health(now)

        def counters(self):
            return {"readings": serial.counters().get("received", 0), "malformed": 2}

    inputs = InputSet({"motion": motion, "status": status, "board": Board()})
    pub = a.publisher(topic("ugv_motion"), "u1")
    for _ in range(60):  # 1.2 s at 50 Hz: motion and board valid, status never came
        pub.put(UGVMotionEstimate(stamp_s=WALL, v_x=0.0, a_x=0.0, omega_z=0.0))
        serial.record()
        clock.t += 0.02
    h = inputs.health()
    assert set(h) == {"motion", "status", "board"} and all(isinstance(v, InputHealth) for v in h.values())
    assert h["motion"].valid and h["board"].valid and not h["status"].alive
    assert inputs.all_valid(names=["motion", "board"]) and not inputs.all_valid()
    assert inputs.failing() == ["status"] and inputs.notes()["status"] == "dead,off-rate,sender-invalid"
    c = inputs.counters()
    assert c["motion_received"] == 60 and c["board_malformed"] == 2 and c["status_received"] == 0
    clock.t += 1.0  # silence
    assert not inputs.all_alive(names=["motion"]) and inputs.health()["motion"].age_s == pytest.approx(1.02)
    with pytest.raises(KeyError):
        inputs.all_valid(names=["camera"])
    with pytest.raises(TypeError):
        inputs.add("bad", object())


def test_status_reporter_publishes_every_period_and_logs_the_same_counters(caplog):
    wall = Clock(WALL)
    bus = InMemoryBus()
    a, b = (InMemoryTransport(bus, fleet="f", wall_clock=wall) for _ in range(2))
    sub = b.subscribe(topic("ugv_status"), "u1", queue_size=100)
    n = {"ticks": 0}
    rep = StatusReporter("ugv/u1", a.publisher(topic("ugv_status"), "u1"), 1.0,
                         lambda: {"ticks": n["ticks"], "huge": 10**30, "neg": -5},
                         notes=lambda: {"encoder": "dead"}, loop_rate_hz=lambda: 49.5, clock=wall)
    with caplog.at_level(logging.INFO, logger="common.node"):
        for _ in range(250):  # 2.5 s of 100 Hz steps
            n["ticks"] += 1
            wall.t += 0.01
            rep.maybe_publish()
    got = sub.drain()
    assert len(got) == 2 and got[0].agent == "ugv/u1" and got[0].loop_rate_hz == 49.5
    ticks = got[-1].counters["ticks"]
    assert abs(ticks - 200) <= 1  # due at 2.0 s of the 10 ms steps (float sums)
    assert got[-1].counters == {"ticks": ticks, "huge": 2**63 - 1, "neg": 0}  # clamped to the wire's int64
    lines = [r.getMessage() for r in caplog.records if r.getMessage().startswith("status ")]
    assert len(lines) == 2 and f"ticks={ticks}" in lines[-1] and "encoder:dead" in lines[-1]


def test_waiting_for_subscribers_ends_at_once_when_stopped():
    t = InMemoryTransport(InMemoryBus(), fleet="f")
    pub = t.publisher(topic("ugv_encoders"), "u1")
    stop = threading.Event()
    threading.Timer(0.2, stop.set).start()
    t0 = time.monotonic()
    assert pub.wait_for_subscribers(60.0, stop=stop) is False
    assert time.monotonic() - t0 < 1.0
