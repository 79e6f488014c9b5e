"""common.messages: JSON round trips, schema version, malformed payloads -> DecodeError, bulk."""

import json

import pytest

from common.messages import (
    SCHEMA_VERSION,
    AgentStatus,
    CameraFrameHeader,
    DecodeError,
    GimbalState,
    SimUGVTruth,
    UAVTelemetry,
    UGVMotionEstimate,
    UGVMotionForecast,
    WheelEncoderTicks,
    bulk_data,
    decode_bulk,
    encode_bulk,
)

EXAMPLES = [
    UGVMotionEstimate(stamp_s=1.5, seq=7, v_x=2.0, a_x=-0.5, omega_z=0.1, a_x_valid=False, valid=False),
    WheelEncoderTicks(stamp_s=2.0, left_ticks=-12, right_ticks=10**12),
    SimUGVTruth(stamp_s=1.0, t_sim_s=0.02, p_N_in_W=(1.0, 2.0, 0.0), yaw_rad=0.3, v_x=1, a_x=0, omega_z=0),
    CameraFrameHeader(stamp_s=1.0, width_px=4, height_px=2, data_bytes=8),
    GimbalState(stamp_s=1.0, gimbal_angle=0.2, gimbal_rate=-0.1),
    UAVTelemetry(stamp_s=1.0, q_W_B=(1.0, 0.0, 0.0, 0.0), omega_B=(0.0, 0.1, 0.0), armed=True),
    UGVMotionForecast(stamp_s=1.0, model="zoh", dt_s=0.05, v_x0=1.0, a_x=[0.0, 0.1], omega_z=[0.0, 0.0]),
    AgentStatus(stamp_s=1.0, agent="ugv/ugv1", uptime_s=3.0, counters={"decode_errors": 2}),
]


@pytest.mark.parametrize("msg", EXAMPLES, ids=lambda m: type(m).__name__)
def test_round_trip_carries_schema_version(msg):
    payload = msg.encode()
    assert json.loads(payload)["schema_version"] == SCHEMA_VERSION
    assert type(msg).decode(payload) == msg


BAD_PAYLOADS = {
    "not json": b"\x00\xffgarbage",
    "empty": b"",
    "json list": b"[1, 2, 3]",
    "missing field": b'{"stamp_s": 1.0, "v_x": 1.0}',
    "wrong type": b'{"stamp_s": "soon", "v_x": 1, "a_x": 0, "omega_z": 0}',
    "nan": b'{"stamp_s": 1.0, "v_x": NaN, "a_x": 0, "omega_z": 0}',
    "unknown field": b'{"stamp_s": 1.0, "v_x": 1, "a_x": 0, "omega_z": 0, "vx": 3}',
    "negative seq": b'{"stamp_s": 1.0, "seq": -1, "v_x": 1, "a_x": 0, "omega_z": 0}',
    "future schema": b'{"schema_version": 99, "stamp_s": 1.0, "v_x": 1, "a_x": 0, "omega_z": 0}',
}


@pytest.mark.parametrize("payload", BAD_PAYLOADS.values(), ids=BAD_PAYLOADS.keys())
def test_malformed_payload_raises_decode_error_only(payload):
    with pytest.raises(DecodeError, match="cannot decode UGVMotionEstimate"):
        UGVMotionEstimate.decode(payload)


def test_decode_error_names_the_field_and_quotes_the_payload():
    with pytest.raises(DecodeError) as ei:
        UGVMotionEstimate.decode(BAD_PAYLOADS["missing field"])
    assert "a_x" in str(ei.value) and "omega_z" in str(ei.value) and "stamp_s" in str(ei.value)
    with pytest.raises(DecodeError, match="schema_version 99"):
        UGVMotionEstimate.decode(BAD_PAYLOADS["future schema"])


def test_forecast_lengths_must_match():
    payload = EXAMPLES[6].encode().replace(b'"omega_z":[0.0,0.0]', b'"omega_z":[0.0]')
    with pytest.raises(DecodeError, match="differ in length"):
        UGVMotionForecast.decode(payload)


def test_bulk_round_trip_and_errors():
    header = CameraFrameHeader(stamp_s=3.0, seq=1, width_px=4, height_px=2, step_bytes=4, data_bytes=8)
    pixels = bytes(range(8))
    payload = encode_bulk(header, pixels)
    got, data = decode_bulk(CameraFrameHeader, payload)
    assert got.model_dump() == header.model_dump() and bytes(data) == pixels and bytes(bulk_data(got)) == pixels
    with pytest.raises(DecodeError, match="raw part is 7 B"):
        decode_bulk(CameraFrameHeader, payload[:-1])
    with pytest.raises(DecodeError, match="magic"):
        decode_bulk(CameraFrameHeader, b"XXXX" + payload[4:])
    with pytest.raises(DecodeError, match="shorter"):
        decode_bulk(CameraFrameHeader, b"CP")
    with pytest.raises(DecodeError, match="truncated"):
        decode_bulk(CameraFrameHeader, payload[:12])
