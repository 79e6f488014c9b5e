"""``ugv_link_ms``: one-way latency of the UGV motion message between processes over Zenoh.

``bench_ugv_link()`` starts ``copa sim ugv`` and ``copa ugv`` as separate processes on
127.0.0.1 (``sim.loopback``), subscribes from this process, and measures for each motion
message ``time.time()`` at receipt minus the message's ``sent_s`` (stamped by the agent's
publisher just before sending). All three processes share the machine's clock, so this is the
true one-way latency (agent serialization + Zenoh + this process's decode). Target: p99 <= 5 ms.
"""

from __future__ import annotations

import threading
import time

import numpy as np

from common.topics import topic
from common.transport import ZenohTransport
from sim.loopback import LoopbackUGV, wait_until

START_TIMEOUT_S = 30.0  # processes up and a first valid estimate received
TARGET_P99_MS = 5.0


def bench_ugv_link(
    n_messages: int = 500,
    warmup_messages: int = 25,
    timeout_s: float = 60.0,
    scenario: str = "scenarios/random.yaml",
    agent_config: str = "ugv.yaml",
) -> dict:
    """Latency (ms) of ``n_messages`` motion messages after ``warmup_messages`` valid ones.

    Returns {"p50", "p99", "max", "mean" (ms), "n", "target_p99"}; raises TimeoutError if the
    loopback pair does not deliver within ``timeout_s`` (s) overall.
    """
    if n_messages < 1:
        raise ValueError("n_messages must be positive")
    t_end = time.monotonic() + timeout_s
    with LoopbackUGV(scenario=scenario, agent_config=agent_config, duration_s=timeout_s + 5.0) as lb:
        transport = ZenohTransport(lb.observer_config())
        try:
            lat: list[float] = []
            seen = [0]
            done = threading.Event()

            def on_motion(msg) -> None:
                now = time.time()
                if not msg.valid or msg.sent_s is None:
                    return
                seen[0] += 1
                if seen[0] > warmup_messages and len(lat) < n_messages:
                    lat.append(now - msg.sent_s)
                    if len(lat) >= n_messages:
                        done.set()

            transport.subscribe(topic("ugv_motion"), lb.robot_id, on_message=on_motion)
            if not wait_until(lambda: seen[0] > 0, min(START_TIMEOUT_S, t_end - time.monotonic())):
                raise TimeoutError(f"no valid motion estimate from the loopback UGV\n{lb.log('agent')[-2000:]}")
            if not done.wait(max(0.0, t_end - time.monotonic())):
                raise TimeoutError(f"only {len(lat)} of {n_messages} messages within {timeout_s} s")
        finally:
            transport.close()
    ms = np.asarray(lat[:n_messages]) * 1e3
    return {
        "p50": float(np.percentile(ms, 50)),
        "p99": float(np.percentile(ms, 99)),
        "max": float(ms.max()),
        "mean": float(ms.mean()),
        "n": int(ms.size),
        "target_p99": TARGET_P99_MS,
    }


if __name__ == "__main__":
    import json

    print(json.dumps(bench_ugv_link(), indent=2))
