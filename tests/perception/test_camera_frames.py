"""uav_agent.perception.frames: CameraFrame <-> bulk CameraFrameHeader + bytes (the node and the
simulator share it); anything inconsistent is a DecodeError."""

import cv2
import numpy as np
import pytest

from common.messages import CameraFrameHeader, DecodeError, decode_bulk, encode_bulk
from uav_agent.perception.frames import decode_frame, encode_frame, frame_from_message, frame_to_message
from uav_agent.perception.types import CameraFrame


def _frame(colour=False, seq=42):
    rng = np.random.default_rng(seq)
    img = rng.integers(0, 256, (48, 64, 3) if colour else (48, 64), dtype=np.uint8)
    return CameraFrame(stamp_s=1_765_000_000.125, image=img, seq=seq, source="cam0")


@pytest.mark.parametrize("colour", [False, True])
def test_raw_round_trip_keeps_pixels_stamp_seq_and_source(colour):
    f = _frame(colour)
    payload = encode_frame(f)
    g = decode_frame(payload)
    assert np.array_equal(g.image, f.image) and g.image.dtype == np.uint8
    assert (g.stamp_s, g.seq, g.source) == (f.stamp_s, f.seq, "cam0")
    header, data = decode_bulk(CameraFrameHeader, payload)
    assert header.encoding == ("bgr8" if colour else "mono8") and header.width_px == 64 and header.height_px == 48
    assert header.step_bytes == 64 * (3 if colour else 1) and header.data_bytes == len(data)


def test_encoding_conversion_and_jpeg():
    f = _frame(colour=True)
    g = decode_frame(encode_frame(f, encoding="mono8", frame_id="left"))
    assert g.image.shape == (48, 64) and g.source == "left"
    assert np.array_equal(g.image, cv2.cvtColor(f.image, cv2.COLOR_BGR2GRAY))
    smooth = CameraFrame(stamp_s=1.0, image=np.tile(np.arange(64, dtype=np.uint8) * 4, (48, 1)), seq=1)
    j = decode_frame(encode_frame(smooth, encoding="jpeg", jpeg_quality=95))
    assert j.image.shape == (48, 64) and np.abs(j.image.astype(int) - smooth.image).max() <= 6


def test_padded_rows_are_understood():
    f = _frame()
    padded = np.zeros((48, 72), np.uint8)
    padded[:, :64] = f.image
    header = CameraFrameHeader(stamp_s=1.0, seq=3, width_px=64, height_px=48, encoding="mono8",
                               step_bytes=72, data_bytes=padded.size)
    g = frame_from_message(header, memoryview(padded.tobytes()))
    assert np.array_equal(g.image, f.image) and g.image.flags["C_CONTIGUOUS"]


def test_inconsistent_messages_raise_decode_error_only():
    f = _frame()
    header, data = frame_to_message(f)
    cases = [
        (header.model_copy(update={"width_px": 65}), data),                      # rows do not add up
        (header.model_copy(update={"step_bytes": 10}), data),                    # step < width
        (header.model_copy(update={"data_bytes": len(data) + 1}), data),         # length mismatch
        (header.model_copy(update={"encoding": "jpeg"}), data),                  # not a JPEG
        (header.model_copy(update={"encoding": "bgr8", "step_bytes": 0}), data),  # 1/3 of the bytes
    ]
    for h, d in cases:
        with pytest.raises(DecodeError):
            frame_from_message(h, d)
    jpeg_header, jpeg = frame_to_message(f, encoding="jpeg")
    with pytest.raises(DecodeError, match="header says"):
        frame_from_message(jpeg_header.model_copy(update={"width_px": 32}), jpeg)
    with pytest.raises(DecodeError):
        decode_frame(b"CPB1\x00\x00\x00\x05{bad}")
    with pytest.raises(DecodeError):
        decode_frame(encode_bulk(header, data[:-1]))
    with pytest.raises(ValueError):
        frame_to_message(CameraFrame(stamp_s=0.0, image=np.zeros((4, 4), np.float32)))
