"""Camera frames on the wire: ``CameraFrame`` <-> bulk ``CameraFrameHeader`` + raw bytes.

The simulator (publisher) and the UAV node (subscriber) share these, so a frame keeps its capture
time (``stamp_s``), ``seq`` and source (``frame_id``) across Zenoh. Encodings: 'mono8' and 'bgr8'
(raw rows, ``step_bytes`` per row, possibly padded) and 'jpeg' (``cv2.imencode``). Anything that
does not fit its header raises ``common.messages.DecodeError`` -- the one error a subscription
counts -- never anything else.
"""

from __future__ import annotations

from typing import Literal

import numpy as np

from common.messages import CameraFrameHeader, DecodeError, decode_bulk, encode_bulk
from uav_agent.perception.detector import frame_problem
from uav_agent.perception.types import CameraFrame

Encoding = Literal["mono8", "bgr8", "jpeg"]


def frame_to_message(frame: CameraFrame, encoding: Encoding | None = None, frame_id: str | None = None,
                     jpeg_quality: int = 90) -> tuple[CameraFrameHeader, bytes]:
    """(header, raw bytes) of a frame; encoding defaults to the image's own (mono8 / bgr8).
    ValueError for an image that is not a mono8 / bgr8 uint8 array."""
    import cv2

    image = frame.image
    problem = frame_problem(image)
    if problem:
        raise ValueError(f"cannot send frame {frame.seq}: {problem}")
    if image.ndim == 3 and image.shape[2] == 1:
        image = image[:, :, 0]
    own = "mono8" if image.ndim == 2 else "bgr8"
    encoding = encoding or own
    h, w = image.shape[:2]
    if encoding == "jpeg":
        ok, buf = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, int(jpeg_quality)])
        if not ok:
            raise ValueError(f"cannot JPEG-encode frame {frame.seq}")
        data, step = buf.tobytes(), 0
    else:
        if encoding != own:
            image = cv2.cvtColor(image, cv2.COLOR_GRAY2BGR if encoding == "bgr8" else cv2.COLOR_BGR2GRAY)
        data = np.ascontiguousarray(image).tobytes()
        step = w * (3 if encoding == "bgr8" else 1)
    header = CameraFrameHeader(stamp_s=frame.stamp_s, seq=frame.seq, frame_id=frame.source or "camera",
                               width_px=w, height_px=h, encoding=encoding, step_bytes=step, data_bytes=len(data))
    if frame_id is not None:
        header.frame_id = frame_id
    return header, data


def frame_from_message(header: CameraFrameHeader, data) -> CameraFrame:
    """The frame a header and its raw bytes describe; DecodeError when they do not agree."""
    import cv2

    raw = memoryview(data).cast("B") if not isinstance(data, (bytes, bytearray)) else memoryview(data)
    w, h = header.width_px, header.height_px
    if len(raw) != header.data_bytes:
        raise DecodeError("CameraFrameHeader", f"raw part is {len(raw)} B, header says {header.data_bytes}")
    if header.encoding == "jpeg":
        try:
            image = cv2.imdecode(np.frombuffer(raw, np.uint8), cv2.IMREAD_UNCHANGED)
        except Exception:  # noqa: BLE001
            image = None
        if image is None:
            raise DecodeError("CameraFrameHeader", "JPEG data does not decode")
        if image.shape[:2] != (h, w):
            raise DecodeError("CameraFrameHeader", f"JPEG is {image.shape[1]}x{image.shape[0]}, header says {w}x{h}")
    else:
        channels = 1 if header.encoding == "mono8" else 3
        step = header.step_bytes or w * channels
        if step < w * channels:
            raise DecodeError("CameraFrameHeader", f"step_bytes {step} < width x channels {w * channels}")
        if len(raw) != step * h:
            raise DecodeError("CameraFrameHeader", f"{len(raw)} B for {h} rows of {step} B")
        rows = np.frombuffer(raw, np.uint8).reshape(h, step)[:, : w * channels]
        image = rows.reshape(h, w, channels) if channels == 3 else rows
        image = np.ascontiguousarray(image)  # owns its memory (the payload buffer may be reused)
    return CameraFrame(stamp_s=header.stamp_s, image=image, seq=header.seq, source=header.frame_id)


def encode_frame(frame: CameraFrame, encoding: Encoding | None = None, frame_id: str | None = None,
                 jpeg_quality: int = 90) -> bytes:
    """The bulk payload (``common.messages.encode_bulk``) of a frame."""
    header, data = frame_to_message(frame, encoding, frame_id, jpeg_quality)
    return encode_bulk(header, data)


def decode_frame(payload) -> CameraFrame:
    """A frame from a bulk payload; DecodeError when it is not a valid one."""
    header, data = decode_bulk(CameraFrameHeader, payload)
    return frame_from_message(header, data)
