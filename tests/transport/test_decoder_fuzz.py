"""Every decoder fuzzed with hypothesis (experiments.bench_decoders: the same properties run with
10^5 inputs as a benchmark): only the decoder's own error, whatever the input; what is accepted
is finite, bounded and round-trips. Plus the hostile inputs of issue 10 spelled out."""

import pytest

from common.messages import (
    MAX_BULK_HEADER_BYTES,
    CameraFrameHeader,
    DecodeError,
    UGVMotionEstimate,
    WheelEncoderTicks,
    decode_bulk,
)
from experiments.bench_decoders import EXAMPLES, decoder_properties, fuzz, message_types

CI_INPUTS_PER_DECODER = 150


def test_every_wire_type_has_a_fuzz_example_and_a_property():
    names = set(decoder_properties())
    assert {f"{t.__name__}.decode" for t in message_types()} <= names
    assert "decode_bulk(CameraFrameHeader)" in names and "encoders.parse_line" in names
    for cls, msg in EXAMPLES.items():
        assert cls.decode(msg.encode()) == msg


def test_fuzz_every_decoder():
    res = fuzz(CI_INPUTS_PER_DECODER, seed=1)
    assert all(c["inputs"] >= CI_INPUTS_PER_DECODER for c in res.values()), res


HOSTILE = {
    "None": None,
    "str": '{"stamp_s": 1.0, "v_x": 0, "a_x": 0, "omega_z": 0}',
    "int": 10**400,
    "float": float("nan"),
    "list": [1, 2, 3],
    "object": object(),
    "deep list": b"[" * 100_000 + b"]" * 100_000,
    "deep object (under the size limit)": b'{"a":' * 2000 + b"1" + b"}" * 2000,
    "400-digit integer": b'{"stamp_s": 1.0, "left_ticks": 1' + b"0" * 400 + b', "right_ticks": 0}',
    "10000-digit integer": b'{"stamp_s": 1.0, "left_ticks": ' + b"7" * 10_000 + b', "right_ticks": 0}',
    "int64 + 1": b'{"stamp_s": 1.0, "left_ticks": 9223372036854775808, "right_ticks": 0}',
    "1e400": b'{"stamp_s": 1e400, "left_ticks": 0, "right_ticks": 0}',
    "NaN": b'{"stamp_s": NaN, "left_ticks": 0, "right_ticks": 0}',
    "stamp as text": b'{"stamp_s": "1.0", "left_ticks": 0, "right_ticks": 0}',
    "ticks as float": b'{"stamp_s": 1.0, "left_ticks": 1.5, "right_ticks": 0}',
    "bool as int": b'{"stamp_s": 1.0, "left_ticks": 0, "right_ticks": 0, "valid": 1}',
    "negative stamp": b'{"stamp_s": -5.0, "left_ticks": 0, "right_ticks": 0}',
    "1 MB": b" " * 1_000_000,
}


@pytest.mark.parametrize("payload", HOSTILE.values(), ids=HOSTILE.keys())
def test_hostile_payloads_are_decode_errors(payload):
    with pytest.raises(DecodeError):
        WheelEncoderTicks.decode(payload)


def test_int64_bounds_are_inclusive():
    ok = WheelEncoderTicks.decode(b'{"stamp_s": 1.0, "left_ticks": 9223372036854775807, "right_ticks": -9223372036854775808}')
    assert ok.left_ticks == 2**63 - 1 and ok.right_ticks == -(2**63)


def test_physical_ranges_are_enforced():
    with pytest.raises(DecodeError, match="v_x"):
        UGVMotionEstimate.decode(b'{"stamp_s": 1.0, "v_x": 1000.0, "a_x": 0, "omega_z": 0}')


def test_bulk_bounds():
    import struct

    from common.messages import BULK_MAGIC

    header = CameraFrameHeader(stamp_s=1.0, width_px=4, height_px=2, data_bytes=8).encode()
    for payload in (
        struct.pack(">4sI", BULK_MAGIC, MAX_BULK_HEADER_BYTES + 1) + header,  # header over its limit
        struct.pack(">4sI", BULK_MAGIC, 2**32 - 1) + header,  # a header length that lies
        struct.pack(">4sI", BULK_MAGIC, len(header)) + header + b"\x00" * 9,  # raw part too long
        None, "text",
    ):
        with pytest.raises(DecodeError):
            decode_bulk(CameraFrameHeader, payload)
    big = CameraFrameHeader.model_construct(stamp_s=1.0, width_px=5000, height_px=5000, data_bytes=25_000_000,
                                            encoding="mono8", step_bytes=0, frame_id="c", schema_version=1, seq=0,
                                            valid=True, sent_s=None)
    with pytest.raises(DecodeError, match="width_px"):
        CameraFrameHeader.decode(big.model_dump_json().encode())  # width x height x channels bounded
