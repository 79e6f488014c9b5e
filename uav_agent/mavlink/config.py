"""Configuration of the flight-controller link (``configs/mavlink.yaml``, section ``link``).

Connection strings, as pymavlink takes them (plus ``serial:``):

- ``udpin:HOST:PORT``  listen on HOST:PORT (PX4 SITL sends to 14540; ``udp:`` is the same);
- ``udpout:HOST:PORT`` send to HOST:PORT, receive the replies on an ephemeral port;
- ``tcp:HOST:PORT`` / ``tcpin:HOST:PORT`` TCP client / server;
- ``serial:DEVICE[:BAUD]`` or a bare ``/dev/...`` path (``baud`` then gives the rate), e.g.
  ``serial:/dev/ttyTHS1:921600`` (pymavlink opens it as ``mavlink_connection(DEVICE, baud=BAUD)``).

Secure by default: listening schemes (udpin, udp, tcpin) must bind a loopback address unless
``allow_non_loopback: true``.
"""

from __future__ import annotations

import ipaddress
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Literal, Union

from pydantic import Field, field_validator, model_validator

from common.config import ConfigError, StrictModel, load_yaml, parse_config

LISTEN_SCHEMES = ("udpin", "udp", "tcpin")
NET_SCHEMES = LISTEN_SCHEMES + ("udpout", "tcp")
LINK_SECTION = "link"
SIM_VEHICLE_SECTION = "sim_vehicle"


@dataclass(frozen=True)
class ConnectionSpec:
    """A parsed connection string: scheme, host/port (network) or device/baud (serial)."""

    text: str
    scheme: str
    host: str = ""
    port: int = 0
    device: str = ""
    baud: int | None = None

    @property
    def listens(self) -> bool:
        return self.scheme in LISTEN_SCHEMES

    def is_loopback(self) -> bool:
        if self.host == "localhost":
            return True
        try:
            return ipaddress.ip_address(self.host).is_loopback
        except ValueError:
            return False

    def pymavlink_device(self) -> str:
        """The string handed to ``mavutil.mavlink_connection``."""
        if self.scheme == "serial":
            return self.device
        scheme = "udpin" if self.scheme == "udp" else self.scheme
        return f"{scheme}:{self.host}:{self.port}"


def parse_connection(text: str) -> ConnectionSpec:
    """Parse a connection string (module docstring); ValueError with a one-line reason otherwise."""
    s = str(text).strip()
    if not s:
        raise ValueError("empty connection string")
    if s.startswith("/dev/") or s.startswith("serial:"):
        rest = s[len("serial:"):] if s.startswith("serial:") else s
        device, baud = rest, None
        head, sep, tail = rest.rpartition(":")
        if sep and tail.isdigit():
            device, baud = head, int(tail)
            if baud <= 0:
                raise ValueError(f"bad baud rate in {s!r}")
        if not device:
            raise ValueError(f"no serial device in {s!r}")
        return ConnectionSpec(s, "serial", device=device, baud=baud)
    scheme, sep, rest = s.partition(":")
    if not sep or scheme not in NET_SCHEMES:
        raise ValueError(f"unknown connection scheme in {s!r}: expected udpin:, udpout:, udp:, tcp:, tcpin:, "
                         "serial: or a /dev/ path")
    host, sep, port_s = rest.rpartition(":")
    if not sep or not host or not port_s.isdigit():
        raise ValueError(f"{s!r}: expected {scheme}:HOST:PORT")
    port = int(port_s)
    if not 1 <= port <= 65535:
        raise ValueError(f"{s!r}: port must be 1..65535")
    return ConnectionSpec(s, scheme, host=host, port=port)


class GimbalV2Config(StrictModel):
    """MAVLink gimbal protocol v2: GIMBAL_MANAGER_SET_PITCHYAW to the gimbal manager (PX4's
    autopilot component), pitch relative to the vehicle body (no PITCH_LOCK flag); feedback from
    GIMBAL_DEVICE_ATTITUDE_STATUS."""

    kind: Literal["mavlink_v2"] = "mavlink_v2"
    gimbal_device_id: int = Field(0, ge=0, le=255, description="0 = all gimbals / the primary one")
    manager_component: int = Field(1, ge=0, le=255, description="component id of the gimbal manager")
    take_control: bool = Field(True, description="send MAV_CMD_DO_GIMBAL_MANAGER_CONFIGURE at start")


class ServoGimbalConfig(StrictModel):
    """A plain pitch servo on an autopilot output, driven by MAV_CMD_DO_SET_ACTUATOR: the angle
    range [angle_min_deg, angle_max_deg] maps linearly to [-1, 1]. There is no sensor: the feedback
    is the commanded angle (rate commands integrated), so servo lag and slip are invisible."""

    kind: Literal["servo"] = "servo"
    actuator: int = Field(1, ge=1, le=6, description="actuator number within the group (param 1..6)")
    actuator_group: int = Field(0, ge=0, le=20, description="param7 index: actuators 6*group + 1 .. + 6")
    angle_min_deg: float = Field(-83.0, ge=-180.0, le=180.0, description="theta at actuator value -1")
    angle_max_deg: float = Field(83.0, ge=-180.0, le=180.0, description="theta at actuator value +1")
    max_step_s: float = Field(0.1, gt=0.0, le=1.0, description="longest interval a rate command is integrated over")
    initial_angle_deg: float = Field(0.0, ge=-180.0, le=180.0, description="assumed angle before the first command")

    @model_validator(mode="after")
    def _range(self) -> "ServoGimbalConfig":
        if not self.angle_min_deg < self.angle_max_deg:
            raise ValueError("angle_min_deg must be below angle_max_deg")
        if not self.angle_min_deg <= self.initial_angle_deg <= self.angle_max_deg:
            raise ValueError("initial_angle_deg must lie in the servo's range")
        return self


GimbalDriverConfig = Annotated[Union[GimbalV2Config, ServoGimbalConfig], Field(discriminator="kind")]


class SigningConfig(StrictModel):
    """MAVLink 2 signing (``uav_agent.mavlink.signing``): key file (0600), timestamp file next to it."""

    key_file: Path = Field(description="32-byte key: raw or 64 hex digits, mode 0600")
    timestamp_file: Path | None = Field(None, description="default: <key_file>.timestamp")
    link_id: int = Field(0, ge=0, le=255, description="signing link id of our outgoing stream")
    reserve_s: float = Field(60.0, gt=0.0, le=3600.0, description="how far ahead the stored timestamp is reserved")


DEFAULT_MESSAGE_RATES_HZ = {
    # what the agent reads, at the rates it uses them: the attitude at the controller's rate, the
    # gimbal's feedback (PX4: 1 Hz on the onboard link)
    "ATTITUDE_QUATERNION": 100.0, "GIMBAL_DEVICE_ATTITUDE_STATUS": 50.0,
    # what it does not read, stopped: pymavlink parses every frame in Python, and the receive
    # thread took ~9 % of the agent's GIL time with PX4's onboard streams on (ATTITUDE 100 Hz,
    # HIGHRES_IMU and GLOBAL_POSITION_INT 50 Hz; py-spy --gil, copa demo, 2 cores); on a robot they
    # also share the serial link's bandwidth
    "ATTITUDE": 0.0, "HIGHRES_IMU": 0.0, "GLOBAL_POSITION_INT": 0.0,
}


class MavlinkLinkConfig(StrictModel):
    """The UAV agent's MAVLink 2 link to a PX4 autopilot (onboard controller side)."""

    kind: Literal["mavlink"] = "mavlink"
    connection: str = Field("udpin:127.0.0.1:14540", description="pymavlink connection string (module docstring)")
    baud: int = Field(921600, gt=0, description="serial baud rate when the connection string gives none")
    allow_non_loopback: bool = Field(False, description="allow udpin/tcpin to bind a non-loopback address")
    source_system: int = Field(1, ge=1, le=255, description="our MAVLink system id (PX4's companion: the vehicle's)")
    source_component: int = Field(191, ge=1, le=255, description="our component id (191 = MAV_COMP_ID_ONBOARD_COMPUTER)")
    target_system: int = Field(0, ge=0, le=255, description="the autopilot's system id; 0 = the first one heard")
    target_component: int = Field(1, ge=1, le=255, description="the autopilot's component id")
    heartbeat_period_s: float = Field(1.0, gt=0.0, le=10.0, description="our HEARTBEAT period (s)")
    link_timeout_s: float = Field(3.0, gt=0.0, le=60.0, description="no heartbeat for this long (s): link lost")
    command_timeout_s: float = Field(1.0, gt=0.0, le=30.0, description="wait for COMMAND_ACK per attempt (s)")
    command_retries: int = Field(2, ge=0, le=10, description="re-sends after a timeout")
    param_timeout_s: float = Field(1.0, gt=0.0, le=30.0, description="wait for PARAM_VALUE per attempt (s)")
    param_retries: int = Field(2, ge=0, le=10)
    poll_interval_s: float = Field(0.02, gt=0.0, le=0.5, description="receive-thread wait (bounds close latency)")
    param_encoding: Literal["bytewise", "c_cast"] = Field(
        "bytewise", description="integer parameters in PARAM_VALUE: PX4 bytewise, ArduPilot c_cast")
    message_rates_hz: dict[str, float] = Field(
        default_factory=lambda: dict(DEFAULT_MESSAGE_RATES_HZ),
        description="MAV_CMD_SET_MESSAGE_INTERVAL requests sent after the first heartbeat (name -> Hz; 0 stops "
                    "the stream: every message the autopilot sends costs a parse in this process)")
    gimbal: GimbalDriverConfig = GimbalV2Config()
    signing: SigningConfig | None = None

    @field_validator("connection")
    @classmethod
    def _parse(cls, v: str) -> str:
        parse_connection(v)  # raises ValueError naming the problem
        return v

    @field_validator("message_rates_hz")
    @classmethod
    def _rates(cls, v: dict[str, float]) -> dict[str, float]:
        from uav_agent.mavlink._pymavlink import mavlink

        for name, hz in v.items():
            if getattr(mavlink, f"MAVLINK_MSG_ID_{name}", None) is None:
                raise ValueError(f"unknown MAVLink message {name!r}")
            if not (math.isfinite(hz) and 0.0 <= hz <= 1000.0):
                raise ValueError(f"{name}: rate must be in [0, 1000] Hz (0: off), got {hz}")
        return v

    @model_validator(mode="after")
    def _loopback(self) -> "MavlinkLinkConfig":
        spec = parse_connection(self.connection)
        if spec.listens and not spec.is_loopback() and not self.allow_non_loopback:
            raise ValueError(f"{self.connection!r} listens on a non-loopback address; "
                             "set allow_non_loopback: true to allow it")
        return self

    @property
    def spec(self) -> ConnectionSpec:
        return parse_connection(self.connection)


def load_sections(path: str | Path) -> dict:
    """The YAML mapping of ``configs/mavlink.yaml`` (or another file): only the sections
    ``link`` and ``sim_vehicle`` are allowed at the top level (ConfigError otherwise)."""
    data = load_yaml(path) or {}
    allowed = {LINK_SECTION, SIM_VEHICLE_SECTION}
    if not isinstance(data, dict) or set(data) - allowed:
        got = sorted(set(data) - allowed) if isinstance(data, dict) else type(data).__name__
        raise ConfigError(f"invalid configuration in {path}: top-level keys must be "
                          f"'{LINK_SECTION}' / '{SIM_VEHICLE_SECTION}' (got {got})")
    return data


def load_link_config(path: str | Path = "mavlink.yaml") -> MavlinkLinkConfig:
    """The ``link`` section of a YAML file (default ``configs/mavlink.yaml``); ConfigError names the field."""
    return parse_config(load_sections(path).get(LINK_SECTION), MavlinkLinkConfig, f"{path} [{LINK_SECTION}]")
