"""``decoder_fuzz``: every decoder of the wire fuzzed with hypothesis; none may raise anything but
its own error, and whatever it accepts must be within the declared bounds and round-trip.

Decoders: ``Message.decode`` of every message type in ``common.topics`` (and ``UAVCommand``),
``decode_bulk`` of the bulk topics, and the serial encoder line parser
(``ugv_agent.encoders.parse_line``, which may raise only ``LineError``). Inputs: arbitrary bytes,
arbitrary JSON, valid messages with a field replaced by a hostile value (huge integers, NaN,
inf, strings, nesting), JSON nested thousands deep, oversized payloads, payloads that are not
bytes at all (None, str, int, list ...), and bulk payloads with lying lengths.

``bench_decoders(n_inputs=100_000)`` runs ``n_inputs`` in total (spread over the decoders) and
returns {"inputs", "seconds", "inputs_per_s", "failures", "per_decoder"}; the tests run the same
properties with fewer inputs (``tests/transport/test_decoder_fuzz.py``). hypothesis is imported
here only (a development dependency, not on robots).
"""

from __future__ import annotations

import json
import math
import struct
import time
from typing import Any, Callable

from common.messages import (
    BULK_MAGIC,
    AgentStatus,
    CameraFrameHeader,
    DecodeError,
    GimbalState,
    Message,
    MPCPlan,
    SimUAVTruth,
    SimUGVTruth,
    UAVCommand,
    UAVStateEstimate,
    UAVTelemetry,
    UGVMotionEstimate,
    UGVMotionForecast,
    WheelEncoderTicks,
    decode_bulk,
    encode_bulk,
)
from common.topics import TOPICS
from ugv_agent.encoders import LineError, format_line, parse_line

EXAMPLES: dict[type[Message], Message] = {
    UGVMotionEstimate: UGVMotionEstimate(stamp_s=1.7e9, seq=3, v_x=2.0, a_x=-0.5, omega_z=0.1, a_x_valid=False),
    WheelEncoderTicks: WheelEncoderTicks(stamp_s=1.7e9, left_ticks=-12, right_ticks=10**12),
    SimUGVTruth: SimUGVTruth(stamp_s=1.7e9, t_sim_s=0.02, p_N_in_W=(1.0, 2.0, 0.0), yaw_rad=0.3, v_x=1, a_x=0,
                             omega_z=0),
    CameraFrameHeader: CameraFrameHeader(stamp_s=1.7e9, width_px=4, height_px=2, data_bytes=8),
    GimbalState: GimbalState(stamp_s=1.7e9, gimbal_angle=0.2, gimbal_rate=-0.1),
    UAVTelemetry: UAVTelemetry(stamp_s=1.7e9, q_W_B=(1.0, 0.0, 0.0, 0.0), omega_B=(0.0, 0.1, 0.0), armed=True),
    UGVMotionForecast: UGVMotionForecast(stamp_s=1.7e9, model="zoh", dt_s=0.05, v_x0=1.0, a_x=[0.0, 0.1],
                                         omega_z=[0.0, 0.0]),
    UAVCommand: UAVCommand(stamp_s=1.7e9, command="land", reason="operator"),
    SimUAVTruth: SimUAVTruth(stamp_s=1.7e9, t_sim_s=3.0, p_B_in_W=(1.0, 0.0, 2.0), v_B_in_W=(0.5, 0.0, 0.0),
                             q_W_B=(1.0, 0.0, 0.0, 0.0), gimbal_angle=0.3, p_B_in_N=(1.0, 0.0, 2.0),
                             q_N_B=(1.0, 0.0, 0.0, 0.0), u_I=-3.0, v_I=None, visible=True, horizontal_distance_m=1.0,
                             armed=True, mode="OFFBOARD", offboard_setpoint_gap_max_s=0.012),
    UAVStateEstimate: UAVStateEstimate(stamp_s=1.7e9, x=[1.0, 0, 2.0, 0, 0, 0, 1.0, 0, 0, 0, 2.0, -1.0, 0.3],
                                       p_ref=(1.0, 0.0, 2.0), v_ref=(0.0, 0.5, 0.0), target_visible=True,
                                       time_since_seen_s=0.0, mode="nominal", phase="follow", estimator="nominal"),
    MPCPlan: MPCPlan(stamp_s=1.7e9, dt_s=0.1, p_B_in_N=[(1.0, 0.0, 2.0), (1.0, 0.05, 2.0)], gimbal_angle=[0.3, 0.31],
                     status="ok", solve_ms=0.6, iterations=25),
    AgentStatus: AgentStatus(stamp_s=1.7e9, agent="ugv/ugv1", uptime_s=3.0, counters={"decode_errors": 2},
                             notes={"encoder": "ok"}),
}


def message_types() -> list[type[Message]]:
    """Every message type on the wire (the registry's, plus UAVCommand)."""
    types = {t.msg_type for t in TOPICS.values()} | {UAVCommand}
    missing = types - set(EXAMPLES)
    if missing:
        raise RuntimeError(f"no fuzz example for {sorted(m.__name__ for m in missing)}: add one to EXAMPLES")
    return sorted(types, key=lambda m: m.__name__)


# --------------------------------------------------------------------------------------------
# Strategies (hypothesis imported lazily)
# --------------------------------------------------------------------------------------------


def strategies():
    """{name: strategy} of hostile inputs (see the module docstring)."""
    from hypothesis import strategies as st

    huge_ints = st.one_of(st.integers(), st.integers(min_value=2**62, max_value=10**400),
                          st.integers(min_value=-(10**400), max_value=-(2**62)))
    floats = st.floats(allow_nan=True, allow_infinity=True)
    scalars = st.one_of(st.none(), st.booleans(), huge_ints, floats, st.text(max_size=40))
    json_values = st.recursive(scalars, lambda inner: st.one_of(st.lists(inner, max_size=6),
                                                                 st.dictionaries(st.text(max_size=12), inner,
                                                                                 max_size=6)), max_leaves=30)

    def dumps(v: Any) -> bytes:
        return json.dumps(v).encode()

    def mutate(cls: type[Message]):
        base = json.loads(EXAMPLES[cls].encode())
        fields = sorted(base) + ["unknown_field"]

        @st.composite
        def build(draw):
            d = dict(base)
            for _ in range(draw(st.integers(1, 3))):
                name = draw(st.sampled_from(fields))
                if draw(st.booleans()) and name in d:
                    del d[name]
                else:
                    d[name] = draw(json_values)
            return dumps(d)

        return build()

    deep = st.integers(1, 20_000).map(lambda n: b"[" * n + b"]" * n)
    deep_obj = st.integers(1, 5_000).map(lambda n: b'{"a":' * n + b"1" + b"}" * n)
    digits = st.integers(1, 20_000).map(lambda n: b'{"stamp_s": 1.7e9, "left_ticks": ' + b"9" * n +
                                        b', "right_ticks": 0}')
    not_bytes = st.one_of(st.none(), st.text(max_size=64), huge_ints, floats, st.lists(st.integers(0, 255)),
                          st.dictionaries(st.text(max_size=5), st.integers()), st.just(object()),
                          st.integers(0, 2**40))
    raw = st.one_of(st.binary(max_size=512), json_values.map(dumps), deep, deep_obj, digits,
                    st.binary(min_size=1, max_size=8).map(lambda b: b * 20_000))

    def payloads(cls: type[Message]):
        return st.one_of(raw, mutate(cls), not_bytes)

    @st.composite
    def bulk(draw):
        head = draw(st.one_of(mutate(CameraFrameHeader), st.just(EXAMPLES[CameraFrameHeader].encode()),
                              st.binary(max_size=64)))
        claimed = draw(st.one_of(st.just(len(head)), st.integers(0, 2**32 - 1)))
        magic = draw(st.one_of(st.just(BULK_MAGIC), st.binary(min_size=4, max_size=4)))
        data = draw(st.one_of(st.binary(max_size=64), st.just(b"\x00" * 8)))
        return draw(st.one_of(st.just(struct.pack(">4sI", magic, claimed) + head + data), st.binary(max_size=64),
                              not_bytes))

    good_line = st.tuples(st.integers(0, 65535), st.integers(-(2**31), 2**31 - 1),
                          st.integers(-(2**31), 2**31 - 1)).map(lambda t: format_line(*t))
    lines = st.one_of(st.binary(max_size=160), good_line,
                      good_line.flatmap(lambda b: st.integers(0, len(b) - 1).map(lambda i: b[:i] + b"9" + b[i + 1:])),
                      st.integers(1, 400).map(lambda n: b"$ENC,1," + b"9" * n + b",0*00\r\n"))
    return {"payloads": payloads, "bulk": bulk(), "lines": lines}


# --------------------------------------------------------------------------------------------
# Properties: what a decoder may do with an input
# --------------------------------------------------------------------------------------------


def _finite_everywhere(v: Any) -> bool:
    if isinstance(v, float):
        return math.isfinite(v)
    if isinstance(v, dict):
        return all(_finite_everywhere(x) for x in v.values())
    if isinstance(v, (list, tuple)):
        return all(_finite_everywhere(x) for x in v)
    return True


def check_message(cls: type[Message], payload: Any) -> bool:
    """Decode ``payload`` as ``cls``: DecodeError or a bounded message that round-trips (True if
    accepted). Raises AssertionError on any other outcome."""
    try:
        msg = cls.decode(payload)
    except DecodeError:
        return False
    except BaseException as err:  # noqa: BLE001 - the property under test
        raise AssertionError(f"{cls.__name__}.decode raised {type(err).__name__}: {err}") from err
    dump = msg.model_dump()
    assert _finite_everywhere(dump), dump
    assert cls.decode(msg.encode()) == msg
    return True


def check_bulk(payload: Any) -> bool:
    try:
        header, data = decode_bulk(CameraFrameHeader, payload)
    except DecodeError:
        return False
    except BaseException as err:  # noqa: BLE001
        raise AssertionError(f"decode_bulk raised {type(err).__name__}: {err}") from err
    assert len(data) == header.data_bytes
    again, _ = decode_bulk(CameraFrameHeader, encode_bulk(header, data))
    assert again.model_dump() == header.model_dump()
    return True


def check_line(line: bytes) -> bool:
    try:
        seq, left, right = parse_line(line, 32)
    except LineError:
        return False
    except BaseException as err:  # noqa: BLE001
        raise AssertionError(f"parse_line raised {type(err).__name__}: {err}") from err
    assert 0 <= seq < 65536 and -(2**31) <= left < 2**32 and -(2**31) <= right < 2**32
    return True


def decoder_properties() -> dict[str, tuple[Any, Callable[[Any], bool]]]:
    """{decoder name: (strategy, check)} for every decoder."""
    s = strategies()
    out: dict[str, tuple[Any, Callable[[Any], bool]]] = {}
    for cls in message_types():
        out[f"{cls.__name__}.decode"] = (s["payloads"](cls), lambda p, cls=cls: check_message(cls, p))
    out["decode_bulk(CameraFrameHeader)"] = (s["bulk"], check_bulk)
    out["encoders.parse_line"] = (s["lines"], check_line)
    return out


def fuzz(n_per_decoder: int, seed: int | None = 0) -> dict[str, dict[str, int]]:
    """Run every decoder's property on ``n_per_decoder`` inputs; {name: {"inputs", "accepted"}}.
    Raises AssertionError (hypothesis' minimal failing input) on a violation."""
    from hypothesis import HealthCheck, Phase, given, seed as hseed, settings

    def make(strategy, check, counts):
        @settings(max_examples=n_per_decoder, database=None, deadline=None, phases=[Phase.generate, Phase.shrink],
                  suppress_health_check=list(HealthCheck))
        @given(strategy)
        def prop(x):
            counts["inputs"] += 1
            counts["accepted"] += bool(check(x))

        return hseed(seed)(prop) if seed is not None else prop

    results: dict[str, dict[str, int]] = {}
    for name, (strategy, check) in decoder_properties().items():
        counts = {"inputs": 0, "accepted": 0}
        make(strategy, check, counts)()
        results[name] = counts
    return results


def bench_decoders(n_inputs: int = 100_000, seed: int | None = 0) -> dict:
    """Fuzz every decoder with ``n_inputs`` inputs in total; the count, the time, and any failure."""
    n_dec = len(decoder_properties())
    per = max(1, -(-n_inputs // n_dec))
    t0 = time.perf_counter()
    failures: list[str] = []
    try:
        per_decoder = fuzz(per, seed)
    except AssertionError as err:
        per_decoder = {}
        failures.append(str(err)[:2000])
    dt = time.perf_counter() - t0
    total = sum(c["inputs"] for c in per_decoder.values())
    return {"inputs": total, "seconds": round(dt, 2), "inputs_per_s": round(total / dt) if dt > 0 else 0,
            "decoders": n_dec, "failures": failures, "per_decoder": per_decoder}


if __name__ == "__main__":
    import argparse

    from common.cliargs import nonneg_int, positive_int

    ap = argparse.ArgumentParser(description="Fuzz every decoder (hypothesis).")
    ap.add_argument("-n", type=positive_int, default=100_000, help="inputs in total (default 100000)")
    ap.add_argument("--seed", type=nonneg_int, default=0, help="hypothesis seed (default 0)")
    a = ap.parse_args()
    print(json.dumps(bench_decoders(a.n, a.seed), indent=2))
