"""Loopback integration: ``copa sim ugv`` and ``copa ugv`` as separate processes over real Zenoh
on 127.0.0.1 with TLS, mutual authentication and access control on (a test PKI), observed from this
(third) process.

- motion estimates arrive at 50 +- 5 Hz and match the simulated truth (matched by stamp) within
  ``ESTIMATOR_RMSE_BOUNDS`` over simulated time [1, 6] s of scenarios/random.yaml (the simulator
  holds t_sim = 0 until the agent subscribes, so that window is the same in every run);
- malformed payloads on the encoder topic (from a session holding the simulator's certificate,
  which may publish there; an integer of 400 digits among them) are rejected and counted by the
  agent (its status message and log line) and on the motion topic by this process's subscription,
  while the agent keeps publishing valid estimates at rate;
- encoder readings stamped 1000 s in the future are rejected and counted, and real readings keep
  flowing (valid estimates at rate afterwards);
- the agent's liveliness token disappears when the agent is killed (SIGKILL).

Free ports are picked at run time, multicast scouting is off, every wait is bounded and both
processes are always stopped (``sim.loopback.LoopbackUGV``).
"""

import math
import signal
import threading
import time

import numpy as np
import pytest

from common.messages import WheelEncoderTicks
from common.topics import liveliness_key, topic
from common.transport import ZenohTransport
from sim.loopback import LoopbackUGV, wait_until
from ugv_agent.odometry import ESTIMATOR_RMSE_BOUNDS

pytestmark = [pytest.mark.integration, pytest.mark.timeout(90)]

START_TIMEOUT_S = 25.0  # two Python processes importing scipy/zenoh on a busy 2-core machine
WINDOW_SIM_S = (1.0, 6.0)  # simulated time compared with the truth
RATE_WINDOW_S = 3.0  # wall-clock window of the receive-rate measurement
RATE_HZ = 50.0
RATE_TOL_HZ = 5.0
N_MALFORMED = 5
EVENT_TIMEOUT_S = 5.0
MIN_VALID_FRACTION = 0.95
PROCESS_LIFE_S = 80.0


class Recorder:
    """Every message of a subscription with its monotonic receive time."""

    def __init__(self):
        self.lock = threading.Lock()
        self.items = []

    def __call__(self, msg):
        with self.lock:
            self.items.append((time.monotonic(), msg))

    def since(self, t0):
        with self.lock:
            return [m for t, m in self.items if t >= t0]

    def all(self):
        with self.lock:
            return [m for _, m in self.items]


@pytest.fixture(scope="module")
def loop(tmp_path_factory):
    lb = LoopbackUGV(scenario="scenarios/random.yaml", agent_config="ugv.yaml", duration_s=PROCESS_LIFE_S,
                     log_dir=tmp_path_factory.mktemp("loopback"))
    transport = None
    try:
        lb.start()
        transport = ZenohTransport(lb.observer_config())
        rec = {"motion": Recorder(), "truth": Recorder()}
        subs = {
            "motion": transport.subscribe(topic("ugv_motion"), lb.robot_id, on_message=rec["motion"]),
            "truth": transport.subscribe(topic("sim_ugv_truth"), lb.robot_id, on_message=rec["truth"]),
            "status": transport.subscribe(topic("ugv_status"), lb.robot_id),
        }
        watch = transport.watch_liveliness("ugv", lb.robot_id)

        def past_window():
            t = subs["truth"].latest
            return t is not None and t.t_sim_s >= WINDOW_SIM_S[1] + 0.2

        up = wait_until(past_window, START_TIMEOUT_S + WINDOW_SIM_S[1])
        assert up, f"simulation did not reach the window\nagent:\n{lb.log('agent')}\nsim:\n{lb.log('sim')}"
        yield lb, transport, subs, rec, watch
    finally:
        if transport is not None:
            transport.close()
        lb.stop()


def test_estimates_at_rate_and_matching_truth(loop):
    lb, _, subs, rec, _ = loop
    t0 = time.monotonic()
    time.sleep(RATE_WINDOW_S)
    rate = len(rec["motion"].since(t0)) / (time.monotonic() - t0)
    assert abs(rate - RATE_HZ) <= RATE_TOL_HZ, rate
    h = subs["motion"].health()
    assert h.valid and abs(h.rate_hz - RATE_HZ) <= RATE_TOL_HZ, h
    assert subs["motion"].seq_errors == 0 and subs["motion"].decode_errors == 0

    truth = {round(t.stamp_s, 6): t for t in rec["truth"].all()}
    lo, hi = WINDOW_SIM_S
    pairs = []
    for m in rec["motion"].all():
        t = truth.get(round(m.stamp_s, 6))
        if t is not None and lo <= t.t_sim_s < hi:
            pairs.append((m, t))
    expected = (hi - lo) * RATE_HZ
    assert len(pairs) >= 0.9 * expected, (len(pairs), expected, lb.log("agent")[-2000:])
    valid = [(m, t) for m, t in pairs if m.valid]
    # invalid only if the machine stalled a process past stale_after_s (estimate flagged stale)
    assert len(valid) >= MIN_VALID_FRACTION * len(pairs), (len(valid), len(pairs))
    pairs = valid
    err = {name: math.sqrt(np.mean([(getattr(m, name) - getattr(t, name)) ** 2 for m, t in pairs]))
           for name in ESTIMATOR_RMSE_BOUNDS}
    lat_ms = [1e3 * (m.sent_s - m.stamp_s) for m, _ in pairs]
    print("loopback RMSE", {k: round(v, 4) for k, v in err.items()}, "rate", round(rate, 2),
          "reading->sent p50 ms", round(float(np.median(lat_ms)), 2))
    for name, bound in ESTIMATOR_RMSE_BOUNDS.items():
        assert err[name] <= bound, (name, err[name])


def rate_and_valid_since(rec, t0):
    after = rec["motion"].since(t0)
    return len(after) / (time.monotonic() - t0), after


def test_malformed_payloads_rejected_counted_and_agent_keeps_publishing(loop):
    lb, transport, subs, rec, _ = loop
    encoders_key = topic("ugv_encoders").key(lb.fleet, lb.robot_id)
    motion_key = topic("ugv_motion").key(lb.fleet, lb.robot_id)
    huge = b'{"stamp_s": %.3f, "left_ticks": 1%s, "right_ticks": 0}' % (time.time(), b"0" * 400)
    bad = [b"garbage", b"{}", b'{"stamp_s": 1.0, "left_ticks": "x", "right_ticks": 0}', b"\xff" * 64, huge]
    assert len(bad) == N_MALFORMED
    injector = ZenohTransport(lb.observer_config("sim/sim1"))  # may publish encoder ticks
    try:
        time.sleep(0.5)  # its session meets the agent's
        for payload in bad:
            injector.put_raw(encoders_key, payload)
            transport.put_raw(motion_key, payload)  # the observer may not: only its own session sees it

        def agent_counted():
            st = subs["status"].latest
            return st is not None and st.counters.get("encoder_malformed") == N_MALFORMED

        assert wait_until(agent_counted, EVENT_TIMEOUT_S), subs["status"].latest
    finally:
        injector.close()
    assert wait_until(lambda: subs["motion"].decode_errors == N_MALFORMED, EVENT_TIMEOUT_S)
    t0 = time.monotonic()
    time.sleep(1.0)
    rate, after = rate_and_valid_since(rec, t0)
    assert abs(rate - RATE_HZ) <= RATE_TOL_HZ
    assert after and sum(m.valid for m in after) >= MIN_VALID_FRACTION * len(after)
    assert lb.agent.poll() is None and lb.sim.poll() is None
    assert wait_until(lambda: f"encoder_malformed={N_MALFORMED}" in lb.log("agent"), EVENT_TIMEOUT_S)


def test_future_stamped_encoder_readings_are_rejected_and_real_ones_keep_flowing(loop):
    lb, _, subs, rec, _ = loop
    forger = ZenohTransport(lb.observer_config("sim/sim1"))
    try:
        pub = forger.publisher(topic("ugv_encoders"), lb.robot_id)
        assert pub.wait_for_subscribers(EVENT_TIMEOUT_S)
        before = subs["status"].latest.counters.get("encoder_stamp_rejected", 0)
        for k in range(N_MALFORMED):
            pub.put(WheelEncoderTicks(stamp_s=time.time() + 1000.0, left_ticks=10**9 + k, right_ticks=10**9 + k))
        t0 = time.monotonic()

        def counted():
            st = subs["status"].latest
            return st is not None and st.counters.get("encoder_stamp_rejected", 0) >= before + N_MALFORMED

        assert wait_until(counted, EVENT_TIMEOUT_S), subs["status"].latest
    finally:
        forger.close()
    time.sleep(1.0)
    rate, after = rate_and_valid_since(rec, t0)
    assert abs(rate - RATE_HZ) <= RATE_TOL_HZ
    assert sum(m.valid for m in after) >= MIN_VALID_FRACTION * len(after)
    assert all(abs(m.v_x) < 20.0 for m in after)  # none of the forged 10^9 ticks got in
    assert lb.agent.poll() is None


def test_liveliness_token_disappears_when_agent_killed(loop):
    lb, _, subs, _, watch = loop
    key = liveliness_key(lb.fleet, "ugv", lb.robot_id)
    assert watch.wait_for(key, alive=True, timeout_s=EVENT_TIMEOUT_S)
    lb.kill(lb.agent, signal.SIGKILL)
    assert lb.agent.returncode == -signal.SIGKILL
    assert watch.wait_for(key, alive=False, timeout_s=EVENT_TIMEOUT_S)
    assert wait_until(lambda: not subs["motion"].alive(), EVENT_TIMEOUT_S)
