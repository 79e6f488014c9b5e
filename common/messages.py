"""Every message on the wire, once, shared by all processes (openpilot ``cereal`` habit).

Small messages are JSON (``Message.encode`` = ``model_dump_json``) carrying ``schema_version``;
bulk payloads (images) are a JSON header plus raw bytes (``encode_bulk`` / ``decode_bulk``).
``decode`` / ``decode_bulk`` raise ``DecodeError`` and nothing else, for ANY input (bytes that are
not a message, a ``str``, ``None``, a number, a 10 MB blob, JSON nested 10,000 deep ...), so a
node can count the rejection, log it and carry on.

Common envelope (``Message``):

- ``stamp_s``: when the data refers to (s, wall clock ``time.time()``, the sender's clock; robots
  keep their clocks in step with chrony/PTP, see ``deploy/README.md``).
- ``seq``: the sender's sequence number, rising by one per message on a topic from 0.
- ``valid``: the sender's own verdict on the data (e.g. odometry still warming up: False).
- ``sent_s``: when the message left the sender (s, wall clock), set by ``Publisher.put``; with
  the receiver's clock it gives the one-way latency.

Bounds: every field declares what it accepts (the wire is untrusted), checked on decode:

- numbers: finite (NaN/inf rejected), within the field's physical range (``Field(ge=, le=)``:
  e.g. |v_x| <= 100 m/s, a quaternion of unit norm); integers within int64 (wheel ticks), so a
  few-hundred-digit integer is a ``DecodeError``, never an ``OverflowError`` further down;
- types strict: ``"1.0"`` is not a number, ``1.5`` is not an int, ``1`` is not a bool;
- strings, lists and maps have a maximum length; every payload has a maximum size
  (``MAX_PAYLOAD_BYTES`` per class, checked before parsing); JSON nesting is limited by the parser;
- bulk payloads: the header at most ``MAX_BULK_HEADER_BYTES``, the raw part exactly what the
  header says and at most ``max_data_bytes()`` (camera frames: width x height x channels);
- stamps: ``decode(payload, window=StampWindow(now_s, max_future_s, max_age_s))`` rejects a
  message stamped further ahead of the receiver's wall clock than ``max_future_s`` or older than
  ``max_age_s`` (``StampError``, a ``DecodeError``); subscriptions always pass a window (offline
  readers of logs do not). Whether a value is plausible for *this* vehicle (its envelope) is the
  consumer's check (e.g. ``ugv_agent.plausibility``), not the decoder's.

Frames and units are stated per field; frames follow ``design.md`` (W world z-up, N the UGV, B
UAV body FLU, C camera OpenCV); quaternions in this module are ``wxyz``.
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass
from typing import Annotated, Any, ClassVar, Literal, TypeVar

from pydantic import BaseModel, ConfigDict, Field, PrivateAttr, StringConstraints, ValidationError, model_validator

SCHEMA_VERSION = 1
"""Version of every schema in this module; bump it on any incompatible change."""

BULK_MAGIC = b"CPB1"
"""First 4 bytes of a bulk payload; followed by a big-endian uint32 header length."""
_BULK_PREFIX = struct.Struct(">4sI")
MAX_BULK_HEADER_BYTES = 4096
"""Largest JSON header of a bulk payload (B)."""

_PREVIEW_BYTES = 48  # how much of a bad payload a DecodeError quotes

INT64_MIN, INT64_MAX = -(2**63), 2**63 - 1
MAX_STAMP_S = 1.0e11
"""Latest acceptable wall-clock stamp (s since 1970: year ~5100); stamps are >= 0."""

# Field types with their bounds (physical ranges, not one vehicle's envelope)
Stamp = Annotated[float, Field(ge=0.0, le=MAX_STAMP_S)]
Int64 = Annotated[int, Field(ge=INT64_MIN, le=INT64_MAX)]
Count = Annotated[int, Field(ge=0, le=INT64_MAX)]
Speed = Annotated[float, Field(ge=-100.0, le=100.0)]  # m/s
Accel = Annotated[float, Field(ge=-100.0, le=100.0)]  # m/s^2
Rate = Annotated[float, Field(ge=-100.0, le=100.0)]  # rad/s
Angle = Annotated[float, Field(ge=-1.0e6, le=1.0e6)]  # rad, unwrapped headings allowed
Position = Annotated[float, Field(ge=-1.0e7, le=1.0e7)]  # m
UnitComponent = Annotated[float, Field(ge=-1.0, le=1.0)]
ShortText = Annotated[str, StringConstraints(max_length=64)]
Text = Annotated[str, StringConstraints(max_length=256)]

MAX_FRAME_SIDE_PX = 4096
CHANNELS = {"mono8": 1, "bgr8": 3, "jpeg": 3}
MAX_ROW_PADDING_BYTES = 64


class DecodeError(ValueError):
    """A payload is not a valid message of the expected type (the reason is in the message)."""

    def __init__(self, msg_type: str, reason: str, payload: Any = b""):
        super().__init__(f"cannot decode {msg_type}: {reason} ({_preview(payload)})")
        self.msg_type = msg_type
        self.reason = reason


class StampError(DecodeError):
    """A message stamped outside the receiver's window (from the future or the far past)."""


def _preview(payload: Any) -> str:
    if isinstance(payload, (bytes, bytearray, memoryview)):
        try:
            n = len(payload)
            raw = bytes(payload[:_PREVIEW_BYTES])
        except (TypeError, ValueError):
            return f"payload {type(payload).__name__}"
        return f"payload {n} B: {raw!r}{'...' if n > _PREVIEW_BYTES else ''}"
    return f"payload of type {type(payload).__name__}, expected bytes"


def _as_bytes(cls_name: str, payload: Any, limit: int) -> bytes:
    """The payload as bytes, or DecodeError (wrong type, over ``limit`` B)."""
    if not isinstance(payload, (bytes, bytearray, memoryview)):
        raise DecodeError(cls_name, "not a bytes payload", payload)
    try:
        n = payload.nbytes if isinstance(payload, memoryview) else len(payload)
    except (TypeError, ValueError) as err:
        raise DecodeError(cls_name, f"unreadable buffer: {err}", b"") from None
    if n > limit:
        raise DecodeError(cls_name, f"payload of {n} B exceeds the {limit} B limit", payload)
    try:
        return bytes(payload)
    except (TypeError, ValueError) as err:
        raise DecodeError(cls_name, f"unreadable buffer: {err}", b"") from None


@dataclass(frozen=True)
class StampWindow:
    """The receiver's acceptance window: now_s (its wall clock, s), max_future_s and max_age_s (s)."""

    now_s: float
    max_future_s: float
    max_age_s: float

    def check(self, msg: "Message", payload: Any = b"") -> None:
        """Raise ``StampError`` if ``msg.stamp_s`` or ``msg.sent_s`` lies outside the window."""
        for name in ("stamp_s", "sent_s"):
            t = getattr(msg, name)
            if t is None:
                continue
            ahead = t - self.now_s
            if ahead > self.max_future_s:
                raise StampError(type(msg).__name__, f"{name} {t:.3f} is {ahead:.3f} s in the future "
                                 f"(limit {self.max_future_s} s)", payload)
            if -ahead > self.max_age_s:
                raise StampError(type(msg).__name__, f"{name} {t:.3f} is {-ahead:.3f} s old "
                                 f"(limit {self.max_age_s} s)", payload)


M = TypeVar("M", bound="Message")


def _validation_reason(err: ValidationError) -> str:
    parts = []
    for e in err.errors(include_input=False, include_url=False)[:4]:
        loc = ".".join(str(p) for p in e["loc"]) or "<root>"
        parts.append(f"{loc}: {e['msg']}")
    return "; ".join(parts)


class Message(BaseModel):
    """Envelope fields of every message (see the module docstring)."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)
    MAX_PAYLOAD_BYTES: ClassVar[int] = 16 * 1024
    """Largest JSON payload of this type (B), checked before parsing."""

    schema_version: int = Field(SCHEMA_VERSION, ge=0, le=2**31 - 1)
    stamp_s: Stamp = Field(description="time the data refers to, s (sender's wall clock)")
    seq: Count = Field(0, description="sender's sequence number on this topic")
    valid: bool = Field(True, description="sender's verdict on the data")
    sent_s: Stamp | None = Field(None, description="time the message was sent, s (wall clock)")
    _bulk_data: memoryview | None = PrivateAttr(None)  # raw part of a bulk payload (decode_bulk)

    def encode(self) -> bytes:
        """The JSON payload (UTF-8 bytes)."""
        return self.model_dump_json().encode()

    @classmethod
    def decode(cls: type[M], payload: Any, window: StampWindow | None = None) -> M:
        """Parse a JSON payload; raise ``DecodeError`` (only) when it is not a valid ``cls``, and
        ``StampError`` when a ``window`` is given and the stamps fall outside it."""
        data = _as_bytes(cls.__name__, payload, cls.MAX_PAYLOAD_BYTES)
        try:
            msg = cls.model_validate_json(data, strict=True)  # the wire is typed strictly
        except ValidationError as err:
            raise DecodeError(cls.__name__, _validation_reason(err), data) from None
        except Exception as err:  # noqa: BLE001 - nothing but DecodeError may leave decode
            raise DecodeError(cls.__name__, f"{type(err).__name__}: {str(err)[:200]}", data) from None
        if msg.schema_version != SCHEMA_VERSION:
            raise DecodeError(
                cls.__name__, f"schema_version {msg.schema_version}, this build speaks {SCHEMA_VERSION}", data
            )
        if window is not None:
            window.check(msg, data)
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

    v_x: Speed
    a_x: Accel
    omega_z: Rate
    v_x_valid: bool = True
    a_x_valid: bool = True
    omega_z_valid: bool = True


class WheelEncoderTicks(Message):
    """Cumulative wheel-encoder counts (ticks, positive = forward wheel rotation) at ``stamp_s``.
    Each within int64; whether a change between readings is plausible is the agent's check."""

    left_ticks: Int64
    right_ticks: Int64


class SimUGVTruth(Message):
    """Simulator only: the UGV truth at ``stamp_s`` (same stamp as the encoder reading taken then).

    t_sim_s: simulated time (s); p_N_in_W (3,) m; yaw_rad heading of x_N in W; v_x (m/s),
    a_x (m/s^2), omega_z (rad/s) in N; speed_cmd_m_s / yaw_rate_cmd_rad_s: the held command.
    """

    t_sim_s: Annotated[float, Field(ge=0.0, le=1.0e9)]
    p_N_in_W: tuple[Position, Position, Position]
    yaw_rad: Angle
    v_x: Speed
    a_x: Accel
    omega_z: Rate
    speed_cmd_m_s: Speed = 0.0
    yaw_rate_cmd_rad_s: Rate = 0.0


class SimUAVTruth(Message):
    """Simulator only: the UAV's truth at ``stamp_s``, for scoring a loopback run; never consumed
    by an agent. t_sim_s: simulated time (s); p_B_in_W, v_B_in_W (3,) m, m/s; q_W_B wxyz;
    gimbal_angle (rad); p_B_in_N (3,) m and q_N_B wxyz relative to the UGV; u_I, v_I: N's origin
    projected in the image (px from the principal point; None when it is behind the camera);
    visible: inside the image and in front; horizontal_distance_m to the UGV; armed, mode: the
    simulated autopilot's state (PX4 mode name); offboard_setpoint_gap_max_s: the longest gap
    between two setpoints received while in OFFBOARD since the last message (s)."""

    t_sim_s: Annotated[float, Field(ge=0.0, le=1.0e9)]
    p_B_in_W: tuple[Position, Position, Position]
    v_B_in_W: tuple[Speed, Speed, Speed]
    q_W_B: tuple[UnitComponent, UnitComponent, UnitComponent, UnitComponent]
    gimbal_angle: Annotated[float, Field(ge=-math.pi, le=math.pi)]
    p_B_in_N: tuple[Position, Position, Position]
    q_N_B: tuple[UnitComponent, UnitComponent, UnitComponent, UnitComponent]
    u_I: Annotated[float, Field(ge=-1.0e6, le=1.0e6)] | None = None
    v_I: Annotated[float, Field(ge=-1.0e6, le=1.0e6)] | None = None
    visible: bool = False
    horizontal_distance_m: Annotated[float, Field(ge=0.0, le=1.0e7)] = 0.0
    armed: bool = False
    mode: ShortText = ""
    offboard_setpoint_gap_max_s: Annotated[float, Field(ge=0.0, le=1.0e6)] = 0.0

    @model_validator(mode="after")
    def _norms(self) -> "SimUAVTruth":
        _unit_norm(self.q_W_B, "q_W_B")
        _unit_norm(self.q_N_B, "q_N_B")
        return self


# --------------------------------------------------------------------------------------------
# UAV
# --------------------------------------------------------------------------------------------


class CameraFrameHeader(Message):
    """Header of a camera frame; the pixels follow as raw bytes (``encode_bulk``).

    ``stamp_s`` is the exposure time. encoding: 'mono8' (1 B/px), 'bgr8' (3 B/px) or 'jpeg';
    step_bytes: bytes per image row (raw encodings: width x channels plus at most 64 B of
    padding); data_bytes: length of the raw part (raw encodings: height x step; jpeg: at most
    width x height x 3). Sides at most ``MAX_FRAME_SIDE_PX``.
    """

    MAX_PAYLOAD_BYTES: ClassVar[int] = MAX_BULK_HEADER_BYTES

    frame_id: ShortText = "camera"
    width_px: int = Field(gt=0, le=MAX_FRAME_SIDE_PX)
    height_px: int = Field(gt=0, le=MAX_FRAME_SIDE_PX)
    encoding: Literal["mono8", "bgr8", "jpeg"] = "mono8"
    step_bytes: int = Field(0, ge=0, le=MAX_FRAME_SIDE_PX * 3 + MAX_ROW_PADDING_BYTES)
    data_bytes: int = Field(ge=0, le=MAX_FRAME_SIDE_PX * MAX_FRAME_SIDE_PX * 3)

    @model_validator(mode="after")
    def _sizes(self) -> "CameraFrameHeader":
        row = self.width_px * CHANNELS[self.encoding]
        if self.encoding == "jpeg":
            if self.data_bytes > self.width_px * self.height_px * 3:
                raise ValueError(f"jpeg of {self.data_bytes} B exceeds width x height x 3")
            return self
        step = self.step_bytes or row
        if not row <= step <= row + MAX_ROW_PADDING_BYTES:
            raise ValueError(f"step_bytes {self.step_bytes} must be in [{row}, {row + MAX_ROW_PADDING_BYTES}]")
        if self.data_bytes != step * self.height_px:
            raise ValueError(f"data_bytes {self.data_bytes} != height x step = {step * self.height_px}")
        return self

    def max_data_bytes(self) -> int:
        """Largest raw part this header allows (B)."""
        return self.data_bytes


class GimbalState(Message):
    """Gimbal pitch angle theta (rad; 0 = optical axis along -z_B) and its rate (rad/s)."""

    gimbal_angle: Annotated[float, Field(ge=-math.pi, le=math.pi)]
    gimbal_rate: Rate = 0.0


def _unit_norm(q: tuple[float, ...], what: str) -> None:
    n = math.sqrt(sum(c * c for c in q))
    if abs(n - 1.0) > 1e-2:
        raise ValueError(f"{what} must have unit norm, |q| = {n:.4f}")


class UAVTelemetry(Message):
    """Autopilot telemetry, already converted from PX4's NED/FRD by the MAVLink link.

    q_W_B: attitude quaternion wxyz (W z-up, B FLU), unit norm; omega_B (3,) body rates rad/s in
    B; thrust_m_s2: mass-normalized collective thrust along +z_B (m/s^2) last commanded;
    armed / offboard: autopilot state; battery_v: pack voltage (V), None if unknown.
    """

    q_W_B: tuple[UnitComponent, UnitComponent, UnitComponent, UnitComponent]
    omega_B: tuple[Rate, Rate, Rate]
    thrust_m_s2: Annotated[float, Field(ge=0.0, le=500.0)] = 0.0
    armed: bool = False
    offboard: bool = False
    battery_v: Annotated[float, Field(ge=0.0, le=1000.0)] | None = None

    @model_validator(mode="after")
    def _norm(self) -> "UAVTelemetry":
        _unit_norm(self.q_W_B, "q_W_B")
        return self


MAX_FORECAST_STEPS = 1000


class UGVMotionForecast(Message):
    """A forecast of the UGV's motion: a_x (m/s^2) and omega_z (rad/s) over H steps of dt_s from
    ``stamp_s``, with v_x0 (m/s) at ``stamp_s``; ``model`` names the predictor (e.g. 'tcn', 'zoh').
    ``common.model.target_motion_sequence`` turns it into Psi_0..H-1. H <= ``MAX_FORECAST_STEPS``."""

    MAX_PAYLOAD_BYTES: ClassVar[int] = 128 * 1024

    model: ShortText
    dt_s: float = Field(gt=0.0, le=10.0)
    v_x0: Speed
    a_x: list[Accel] = Field(min_length=1, max_length=MAX_FORECAST_STEPS)
    omega_z: list[Rate] = Field(min_length=1, max_length=MAX_FORECAST_STEPS)

    @model_validator(mode="after")
    def _same_length(self) -> "UGVMotionForecast":
        if len(self.a_x) != len(self.omega_z):
            raise ValueError(f"a_x ({len(self.a_x)}) and omega_z ({len(self.omega_z)}) differ in length")
        return self


MAX_PLAN_STEPS = 200


class UAVStateEstimate(Message):
    """The UAV agent's belief at ``stamp_s`` (its control cycle): x (13,) the relative state in
    ``common.model``'s layout (p_B_in_N m, v_B_in_N m/s, q_N_B wxyz, u_I, v_I px, gimbal_angle
    rad) the controller used; p_ref, v_ref (3,) the reference relative position/velocity of B in N
    at ``stamp_s`` (m, m/s); target_visible, time_since_seen_s (s; None before the first sight);
    mode: 'nominal' | 'degraded' | 'failsafe'; phase: the flight sequence's phase; estimator:
    the estimator's status ('' with truth perception); loop_ms, mpc_ms, detect_ms: timings (ms) of
    the previous control cycle, its MPC step and the latest frame's detection; ``valid`` False
    while there is no state."""

    x: list[Annotated[float, Field(ge=-1.0e7, le=1.0e7)]] = Field(min_length=13, max_length=13)
    p_ref: tuple[Position, Position, Position]
    v_ref: tuple[Speed, Speed, Speed]
    target_visible: bool = False
    time_since_seen_s: Annotated[float, Field(ge=0.0, le=1.0e9)] | None = None
    mode: ShortText = "nominal"
    phase: ShortText = ""
    estimator: ShortText = ""
    loop_ms: float = Field(0.0, ge=0.0, le=1.0e6, description="the previous control cycle's duration (ms)")
    mpc_ms: float = Field(0.0, ge=0.0, le=1.0e6, description="the MPC's share of it (ms)")
    detect_ms: float = Field(0.0, ge=0.0, le=1.0e6, description="the latest frame's detection (ms)")


class MPCPlan(Message):
    """The MPC's plan at ``stamp_s``: the planned relative positions of B in N at stamp + k dt_s,
    k = 0..H (m), the planned gimbal angles (rad), the step's status ('ok', 'fallback_shift',
    'fallback_hover', ...), its solve time (ms) and OSQP iterations."""

    MAX_PAYLOAD_BYTES: ClassVar[int] = 64 * 1024

    dt_s: float = Field(gt=0.0, le=10.0)
    p_B_in_N: list[tuple[Position, Position, Position]] = Field(min_length=1, max_length=MAX_PLAN_STEPS + 1)
    gimbal_angle: list[Annotated[float, Field(ge=-10.0, le=10.0)]] = Field(min_length=1,
                                                                           max_length=MAX_PLAN_STEPS + 1)
    status: ShortText = "ok"
    solve_ms: float = Field(0.0, ge=0.0, le=1.0e6)
    iterations: Count = 0

    @model_validator(mode="after")
    def _same_length(self) -> "MPCPlan":
        if len(self.p_B_in_N) != len(self.gimbal_angle):
            raise ValueError("p_B_in_N and gimbal_angle differ in length")
        return self


class UAVCommand(Message):
    """An operator's command to a UAV agent (``copa uav land``), on ``copa/<fleet>/uav/<id>/cmd``.

    command: 'land' (land where it is, then disarm); reason: free text for the log (<= 256 chars).
    Only the UAV's own identity may publish it (Zenoh access control, ``common.security``).
    """

    command: Literal["land"]
    reason: Text = ""


# --------------------------------------------------------------------------------------------
# Diagnostics
# --------------------------------------------------------------------------------------------

MAX_STATUS_ENTRIES = 256


class AgentStatus(Message):
    """Periodic health of an agent: ``counters`` (e.g. 'decode_errors', 'overruns',
    'published') are cumulative since start (int64, >= 0); ``loop_rate_hz`` the measured main-loop
    rate; ``uptime_s`` since start (s); ``notes`` short human-readable states. At most
    ``MAX_STATUS_ENTRIES`` counters and notes, keys <= 64 chars, notes <= 256 chars."""

    MAX_PAYLOAD_BYTES: ClassVar[int] = 64 * 1024

    agent: ShortText
    uptime_s: float = Field(ge=0.0, le=1.0e10)
    loop_rate_hz: float = Field(0.0, ge=0.0, le=1.0e6)
    counters: dict[ShortText, Count] = Field(default_factory=dict, max_length=MAX_STATUS_ENTRIES)
    notes: dict[ShortText, Text] = Field(default_factory=dict, max_length=MAX_STATUS_ENTRIES)


# --------------------------------------------------------------------------------------------
# Bulk payloads
# --------------------------------------------------------------------------------------------

MAX_BULK_PAYLOAD_BYTES = _BULK_PREFIX.size + MAX_BULK_HEADER_BYTES + MAX_FRAME_SIDE_PX * MAX_FRAME_SIDE_PX * 3


def encode_bulk(header: Message, data: bytes | bytearray | memoryview) -> bytes:
    """``BULK_MAGIC``, uint32 big-endian header length, the header's JSON, then ``data``."""
    head = header.encode()
    if len(head) > MAX_BULK_HEADER_BYTES:
        raise ValueError(f"bulk header of {len(head)} B exceeds {MAX_BULK_HEADER_BYTES} B")
    return _BULK_PREFIX.pack(BULK_MAGIC, len(head)) + head + bytes(data)


def decode_bulk(cls: type[M], payload: Any, window: StampWindow | None = None) -> tuple[M, memoryview]:
    """Split a bulk payload into its header (a ``cls``) and a view of the raw bytes.

    The header also keeps the view (``bulk_data(header)``; a private attribute, so compare
    decoded headers by ``model_dump()``).

    Raises ``DecodeError`` (only) on a payload that is not bytes or is over
    ``MAX_BULK_PAYLOAD_BYTES``, a bad prefix, a header over ``MAX_BULK_HEADER_BYTES`` or truncated,
    a bad header, or a raw part of another length than the header's ``data_bytes``.
    """
    name = getattr(cls, "__name__", "bulk")
    view = memoryview(_as_bytes(name, payload, MAX_BULK_PAYLOAD_BYTES))
    if len(view) < _BULK_PREFIX.size:
        raise DecodeError(name, "bulk payload shorter than its prefix", view)
    magic, n_head = _BULK_PREFIX.unpack_from(view)
    if magic != BULK_MAGIC:
        raise DecodeError(name, f"bulk magic {magic!r}, expected {BULK_MAGIC!r}", view)
    if n_head > MAX_BULK_HEADER_BYTES:
        raise DecodeError(name, f"bulk header of {n_head} B exceeds {MAX_BULK_HEADER_BYTES} B", view[:16])
    start = _BULK_PREFIX.size
    if len(view) < start + n_head:
        raise DecodeError(name, f"header of {n_head} B truncated", view)
    header = cls.decode(view[start : start + n_head], window)
    data = view[start + n_head :]
    expected = getattr(header, "data_bytes", None)
    if expected is not None and expected != len(data):
        raise DecodeError(name, f"raw part is {len(data)} B, header says {expected}", view[:start])
    header._bulk_data = data
    return header, data


def bulk_data(msg: Message) -> memoryview:
    """The raw bytes that came with a decoded bulk header (empty if none)."""
    return msg._bulk_data if msg._bulk_data is not None else memoryview(b"")
