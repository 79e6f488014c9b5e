"""Every message on the wire, once, shared by all processes (openpilot ``cereal`` habit).

Small messages are JSON (``Message.encode`` = ``model_dump_json``) carrying ``schema_version``;
bulk payloads (images) are a JSON header plus raw bytes (``encode_bulk`` / ``decode_bulk``).
Decoding a payload that is not a valid message of the expected type raises ``DecodeError``
(never anything else), so a node can count it, log it and carry on.

Common envelope (``Message``):

- ``stamp_s``: when the data refers to (s, wall clock ``time.time()``, the sender's clock; robots
  keep their clocks in step with chrony/PTP, see ``deploy/README.md``).
- ``seq``: the sender's sequence number, rising by one per message on a topic from 0.
- ``valid``: the sender's own verdict on the data (e.g. odometry still warming up: False).
- ``sent_s``: when the message left the sender (s, wall clock), set by ``Publisher.put``; with
  the receiver's clock it gives the one-way latency.

Floats must be finite (NaN/inf fail to decode). Frames and units are stated per field; frames
follow ``design.md`` (W world z-up, N the UGV, B UAV body FLU, C camera OpenCV); quaternions in
this module are ``wxyz``.
"""

from __future__ import annotations

import struct
from typing import Literal, TypeVar

from pydantic import BaseModel, ConfigDict, Field, PrivateAttr, ValidationError, model_validator

SCHEMA_VERSION = 1
"""Version of every schema in this module; bump it on any incompatible change."""

BULK_MAGIC = b"CPB1"
"""First 4 bytes of a bulk payload; followed by a big-endian uint32 header length."""
_BULK_PREFIX = struct.Struct(">4sI")

_PREVIEW_BYTES = 48  # how much of a bad payload a DecodeError quotes


class DecodeError(ValueError):
    """A payload is not a valid message of the expected type (the reason is in the message)."""

    def __init__(self, msg_type: str, reason: str, payload: bytes | bytearray | memoryview = b""):
        raw = bytes(payload[:_PREVIEW_BYTES])
        more = "..." if len(payload) > _PREVIEW_BYTES else ""
        super().__init__(f"cannot decode {msg_type}: {reason} (payload {len(payload)} B: {raw!r}{more})")
        self.msg_type = msg_type
        self.reason = reason


M = TypeVar("M", bound="Message")


def _validation_reason(err: ValidationError) -> str:
    parts = []
    for e in err.errors()[:4]:
        loc = ".".join(str(p) for p in e["loc"]) or "<root>"
        parts.append(f"{loc}: {e['msg']}")
    return "; ".join(parts)


class Message(BaseModel):
    """Envelope fields of every message (see the module docstring)."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)

    schema_version: int = SCHEMA_VERSION
    stamp_s: float = Field(description="time the data refers to, s (sender's wall clock)")
    seq: int = Field(0, ge=0, description="sender's sequence number on this topic")
    valid: bool = Field(True, description="sender's verdict on the data")
    sent_s: float | None = Field(None, description="time the message was sent, s (wall clock)")
    _bulk_data: memoryview | None = PrivateAttr(None)  # raw part of a bulk payload (decode_bulk)

    def encode(self) -> bytes:
        """The JSON payload (UTF-8 bytes)."""
        return self.model_dump_json().encode()

    @classmethod
    def decode(cls: type[M], payload: bytes | bytearray | memoryview) -> M:
        """Parse a JSON payload; raise ``DecodeError`` when it is not a valid ``cls``."""
        try:
            msg = cls.model_validate_json(bytes(payload))
        except ValidationError as err:
            raise DecodeError(cls.__name__, _validation_reason(err), payload) from None
        except Exception as err:  # noqa: BLE001 - nothing but DecodeError may leave decode
            raise DecodeError(cls.__name__, f"{type(err).__name__}: {err}", payload) from None
        if msg.schema_version != SCHEMA_VERSION:
            raise DecodeError(
                cls.__name__, f"schema_version {msg.schema_version}, this build speaks {SCHEMA_VERSION}", payload
            )
        return msg


# --------------------------------------------------------------------------------------------
# UGV
# --------------------------------------------------------------------------------------------


class UGVMotionEstimate(Message):
    """The UGV's motion primitives from its wheel odometry, in N (x forward, z up).

    v_x: forward speed (m/s); a_x: forward acceleration (m/s^2); omega_z: yaw rate (rad/s).
    Each has a validity flag (e.g. a_x is invalid while the low-pass warms up); ``valid`` is
    False when any of them is, or when the encoders went stale. ``stamp_s`` is the time of the
    encoder reading the estimate was made from.
    """

    v_x: float
    a_x: float
    omega_z: float
    v_x_valid: bool = True
    a_x_valid: bool = True
    omega_z_valid: bool = True


class WheelEncoderTicks(Message):
    """Cumulative wheel-encoder counts (ticks, positive = forward wheel rotation) at ``stamp_s``."""

    left_ticks: int
    right_ticks: int


class SimUGVTruth(Message):
    """Simulator only: the UGV truth at ``stamp_s`` (same stamp as the encoder reading taken then).

    t_sim_s: simulated time (s); p_N_in_W (3,) m; yaw_rad heading of x_N in W; v_x (m/s),
    a_x (m/s^2), omega_z (rad/s) in N; speed_cmd_m_s / yaw_rate_cmd_rad_s: the held command.
    """

    t_sim_s: float
    p_N_in_W: tuple[float, float, float]
    yaw_rad: float
    v_x: float
    a_x: float
    omega_z: float
    speed_cmd_m_s: float = 0.0
    yaw_rate_cmd_rad_s: float = 0.0


# --------------------------------------------------------------------------------------------
# UAV
# --------------------------------------------------------------------------------------------


class CameraFrameHeader(Message):
    """Header of a camera frame; the pixels follow as raw bytes (``encode_bulk``).

    ``stamp_s`` is the exposure time. encoding: 'mono8' (1 B/px), 'bgr8' (3 B/px) or 'jpeg';
    step_bytes: bytes per image row (raw encodings); data_bytes: length of the raw part.
    """

    frame_id: str = "camera"
    width_px: int = Field(gt=0)
    height_px: int = Field(gt=0)
    encoding: Literal["mono8", "bgr8", "jpeg"] = "mono8"
    step_bytes: int = Field(0, ge=0)
    data_bytes: int = Field(ge=0)


class GimbalState(Message):
    """Gimbal pitch angle theta (rad; 0 = optical axis along -z_B) and its rate (rad/s)."""

    gimbal_angle: float
    gimbal_rate: float = 0.0


class UAVTelemetry(Message):
    """Autopilot telemetry, already converted from PX4's NED/FRD by the MAVLink link.

    q_W_B: attitude quaternion wxyz (W z-up, B FLU); omega_B (3,) body rates rad/s in B;
    thrust_mps2: mass-normalized collective thrust along +z_B (m/s^2) last commanded;
    armed / offboard: autopilot state; battery_v: pack voltage (V), None if unknown.
    """

    q_W_B: tuple[float, float, float, float]
    omega_B: tuple[float, float, float]
    thrust_mps2: float = 0.0
    armed: bool = False
    offboard: bool = False
    battery_v: float | None = None


class UGVMotionForecast(Message):
    """A forecast of the UGV's motion: a_x (m/s^2) and omega_z (rad/s) over H steps of dt_s from
    ``stamp_s``, with v_x0 (m/s) at ``stamp_s``; ``model`` names the predictor (e.g. 'tcn', 'zoh').
    ``common.model.target_motion_sequence`` turns it into Psi_0..H-1."""

    model: str
    dt_s: float = Field(gt=0.0)
    v_x0: float
    a_x: list[float] = Field(min_length=1)
    omega_z: list[float] = Field(min_length=1)

    @model_validator(mode="after")
    def _same_length(self) -> "UGVMotionForecast":
        if len(self.a_x) != len(self.omega_z):
            raise ValueError(f"a_x ({len(self.a_x)}) and omega_z ({len(self.omega_z)}) differ in length")
        return self


# --------------------------------------------------------------------------------------------
# Diagnostics
# --------------------------------------------------------------------------------------------


class AgentStatus(Message):
    """Periodic health of an agent: ``counters`` (e.g. 'decode_errors', 'overruns',
    'published') are cumulative since start; ``loop_rate_hz`` the measured main-loop rate;
    ``uptime_s`` since start (s); ``notes`` short human-readable states."""

    agent: str
    uptime_s: float = Field(ge=0.0)
    loop_rate_hz: float = Field(0.0, ge=0.0)
    counters: dict[str, int] = Field(default_factory=dict)
    notes: dict[str, str] = Field(default_factory=dict)


# --------------------------------------------------------------------------------------------
# Bulk payloads
# --------------------------------------------------------------------------------------------


def encode_bulk(header: Message, data: bytes | bytearray | memoryview) -> bytes:
    """``BULK_MAGIC``, uint32 big-endian header length, the header's JSON, then ``data``."""
    head = header.encode()
    return _BULK_PREFIX.pack(BULK_MAGIC, len(head)) + head + bytes(data)


def decode_bulk(cls: type[M], payload: bytes | bytearray | memoryview) -> tuple[M, memoryview]:
    """Split a bulk payload into its header (a ``cls``) and a view of the raw bytes.

    The header also keeps the view (``bulk_data(header)``; a private attribute, so compare
    decoded headers by ``model_dump()``).

    Raises ``DecodeError`` on a bad prefix, a truncated header, a bad header, or (for headers
    with ``data_bytes``) a raw part of the wrong length.
    """
    view = memoryview(bytes(payload))
    if len(view) < _BULK_PREFIX.size:
        raise DecodeError(cls.__name__, "bulk payload shorter than its prefix", view)
    magic, n_head = _BULK_PREFIX.unpack_from(view)
    if magic != BULK_MAGIC:
        raise DecodeError(cls.__name__, f"bulk magic {magic!r}, expected {BULK_MAGIC!r}", view)
    start = _BULK_PREFIX.size
    if len(view) < start + n_head:
        raise DecodeError(cls.__name__, f"header of {n_head} B truncated", view)
    header = cls.decode(view[start : start + n_head])
    data = view[start + n_head :]
    expected = getattr(header, "data_bytes", None)
    if expected is not None and expected != len(data):
        raise DecodeError(cls.__name__, f"raw part is {len(data)} B, header says {expected}", view[:start])
    header._bulk_data = data
    return header, data


def bulk_data(msg: Message) -> memoryview:
    """The raw bytes that came with a decoded bulk header (empty if none)."""
    return msg._bulk_data if msg._bulk_data is not None else memoryview(b"")
