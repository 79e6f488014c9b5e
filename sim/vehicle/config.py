"""Configuration of the simulated PX4 vehicle (``configs/mavlink.yaml``, section ``sim_vehicle``).

Defaults follow PX4: the MAVLink instance an offboard computer talks to in SITL (``mavlink start
-u 14580 -o 14540 -m onboard``: listen on 14580, send to 14540, the "onboard" stream set), stream
rates of ``MAVLINK_MODE_ONBOARD`` in PX4-Autopilot ``src/modules/mavlink/mavlink_main.cpp``
(``configure_streams_to_default``), and PX4's parameter defaults (names as in PX4).
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Literal

from pydantic import Field, model_validator

from common.config import StrictModel, parse_config
from common.realtime import GcConfig


class EndpointConfig(StrictModel):
    """UDP endpoint: listen on ``listen``, send to ``send_to`` and to every peer that talks to us."""

    listen_host: str = Field("127.0.0.1", description="address the vehicle listens on")
    listen_port: int = Field(14580, ge=0, le=65535, description="0 = any free port")
    send_to_host: str = Field("127.0.0.1", description="the offboard computer (PX4 SITL: 127.0.0.1:14540)")
    send_to_port: int = Field(14540, ge=1, le=65535)
    allow_non_loopback: bool = Field(False, description="allow a non-loopback listen address")
    max_peers: int = Field(4, ge=1, le=64, description="further senders answered besides send_to")
    peer_timeout_s: float = Field(10.0, gt=0.0, le=3600.0, description="forget a silent peer after this long")
    system_id: int = Field(1, ge=1, le=255)
    component_id: int = Field(1, ge=1, le=255)
    signing_key_file: Path | None = Field(None, description="MAVLink 2 signing key (0600); None = signing off")
    signing_timestamp_file: Path | None = Field(None, description="default: <key>.vehicle.timestamp")
    signing_link_id: int = Field(0, ge=0, le=255)

    @model_validator(mode="after")
    def _loopback(self) -> "EndpointConfig":
        import ipaddress

        try:
            loop = self.listen_host == "localhost" or ipaddress.ip_address(self.listen_host).is_loopback
        except ValueError:
            raise ValueError(f"listen_host must be an IP address or 'localhost', got {self.listen_host!r}") from None
        if not loop and not self.allow_non_loopback:
            raise ValueError(f"listen_host {self.listen_host!r} is not loopback; set allow_non_loopback: true")
        return self


class StreamRatesConfig(StrictModel):
    """Telemetry rates (Hz; 0 = off), PX4's onboard-mode defaults. MAV_CMD_SET_MESSAGE_INTERVAL
    changes them at run time (PX4 streams GIMBAL_DEVICE_ATTITUDE_STATUS at 1 Hz on this link; the
    agent asks for more)."""

    HEARTBEAT: float = Field(1.0, ge=0.0, le=1000.0)
    ATTITUDE: float = Field(100.0, ge=0.0, le=1000.0)
    ATTITUDE_QUATERNION: float = Field(50.0, ge=0.0, le=1000.0)
    HIGHRES_IMU: float = Field(50.0, ge=0.0, le=1000.0)
    LOCAL_POSITION_NED: float = Field(30.0, ge=0.0, le=1000.0)
    GLOBAL_POSITION_INT: float = Field(50.0, ge=0.0, le=1000.0)
    HOME_POSITION: float = Field(0.5, ge=0.0, le=1000.0)
    EXTENDED_SYS_STATE: float = Field(5.0, ge=0.0, le=1000.0)
    SYS_STATUS: float = Field(5.0, ge=0.0, le=1000.0)
    GIMBAL_DEVICE_ATTITUDE_STATUS: float = Field(1.0, ge=0.0, le=1000.0)


class Px4ParamsConfig(StrictModel):
    """PX4 parameters the simulated vehicle honours (PX4 names and defaults unless noted).
    MPC_THR_HOVER is not here: the vehicle reports the plant's true hover-thrust fraction."""

    COM_OF_LOSS_T: float = Field(1.0, ge=0.0, le=60.0, description="offboard setpoint timeout (s)")
    COM_OBL_RC_ACT: int = Field(4, ge=0, le=7, description="offboard-loss action; PX4 default 0 (Position), "
                                "4 (Land) here: with no RC, hold then land (see README)")
    COM_FAIL_ACT_T: float = Field(5.0, ge=0.0, le=25.0, description="hold this long before a delayed failsafe action")
    COM_DISARM_LAND: float = Field(2.0, ge=-1.0, le=20.0, description="auto-disarm after landing (s); <= 0 off")
    COM_DISARM_PRFLT: float = Field(10.0, ge=-1.0, le=60.0, description="auto-disarm if no takeoff (s); <= 0 off")
    MIS_TAKEOFF_ALT: float = Field(2.5, ge=0.0, le=80.0, description="takeoff height above home (m)")
    MPC_TKO_SPEED: float = Field(1.5, gt=0.0, le=5.0, description="takeoff climb rate (m/s)")
    MPC_LAND_SPEED: float = Field(0.7, gt=0.0, le=5.0, description="landing descent rate (m/s)")
    MPC_XY_VEL_MAX: float = Field(5.0, gt=0.0, le=20.0, description="horizontal speed limit in auto modes (m/s)")
    MPC_Z_VEL_MAX_UP: float = Field(3.0, gt=0.0, le=8.0)
    MPC_Z_VEL_MAX_DN: float = Field(1.5, gt=0.0, le=4.0)
    MPC_TILTMAX_AIR: float = Field(35.0, gt=0.0, le=89.0, description="tilt limit (deg)")
    NAV_ACC_RAD: float = Field(0.3, gt=0.0, le=10.0, description="takeoff/RTL acceptance radius (m)")


class AutopilotGainsConfig(StrictModel):
    """The vehicle's own cascaded controller in non-offboard modes (position P -> velocity PI ->
    tilt / thrust -> attitude P -> body rates). Not PX4's controller; just steady."""

    position_gain_per_s: float = Field(1.0, gt=0.0, le=20.0)
    velocity_gain_per_s: float = Field(2.5, gt=0.0, le=50.0)
    velocity_integral_per_s2: float = Field(0.8, ge=0.0, le=50.0)
    integral_limit_m_s2: float = Field(2.0, ge=0.0, le=10.0)
    attitude_gain_per_s: float = Field(5.0, gt=0.0, le=50.0)
    yaw_gain_per_s: float = Field(2.0, gt=0.0, le=50.0)


class BatteryConfig(StrictModel):
    full_v: float = Field(16.8, gt=0.0, le=100.0)
    empty_v: float = Field(14.0, gt=0.0, le=100.0)
    flight_time_s: float = Field(1200.0, gt=0.0, description="armed time from full to empty")
    hover_current_a: float = Field(20.0, ge=0.0, le=500.0)

    @model_validator(mode="after")
    def _order(self) -> "BatteryConfig":
        if not self.empty_v < self.full_v:
            raise ValueError("empty_v must be below full_v")
        return self


class HomeConfig(StrictModel):
    """Where W's origin is on Earth (GLOBAL_POSITION_INT / HOME_POSITION; PX4 SITL's default)."""

    lat_deg: float = Field(47.397742, ge=-89.0, le=89.0)
    lon_deg: float = Field(8.545594, ge=-180.0, le=180.0)
    alt_amsl_m: float = Field(488.0, ge=-500.0, le=9000.0)


class GimbalDeviceConfig(StrictModel):
    """The simulated gimbal device: angle commands are tracked by a P loop on the servo's rate."""

    angle_gain_per_s: float = Field(8.0, gt=0.0, le=100.0)
    actuator: int = Field(1, ge=1, le=6, description="MAV_CMD_DO_SET_ACTUATOR index driving the pitch servo")
    actuator_group: int = Field(0, ge=0, le=20)


class VehicleSimConfig(StrictModel):
    """``copa sim vehicle``: the simulated PX4 vehicle."""

    endpoint: EndpointConfig = EndpointConfig()
    streams: StreamRatesConfig = StreamRatesConfig()
    params: Px4ParamsConfig = Px4ParamsConfig()
    autopilot: AutopilotGainsConfig = AutopilotGainsConfig()
    battery: BatteryConfig = BatteryConfig()
    home: HomeConfig = HomeConfig()
    gimbal: GimbalDeviceConfig = GimbalDeviceConfig()
    start: Literal["ground", "air"] = Field(
        "ground", description="ground: disarmed on the ground below the scenario's start; air: the scenario's "
        "initial state, armed, in AUTO.LOITER")
    ugv_start: Literal["immediately", "offboard"] = Field(
        "immediately", description="offboard: hold the UGV (time 0, nothing published) until OFFBOARD is first entered")
    frame_rate_hz: float = Field(30.0, gt=0.0, le=240.0, description="rate of the frame-sink hook (camera)")
    ground_z_m: float = Field(0.0, description="ground height in W")
    landed_speed_m_s: float = Field(0.3, gt=0.0, le=5.0, description="on the ground and slower: landed")
    gc: GcConfig = GcConfig()

    @model_validator(mode="after")
    def _finite(self) -> "VehicleSimConfig":
        if not math.isfinite(self.ground_z_m):
            raise ValueError("ground_z_m must be finite")
        return self


def load_vehicle_sim_config(path: str | Path | None = "mavlink.yaml") -> VehicleSimConfig:
    """The ``sim_vehicle`` section of a YAML file (default ``configs/mavlink.yaml``)."""
    if path is None:
        return VehicleSimConfig()
    from uav_agent.mavlink.config import SIM_VEHICLE_SECTION, load_sections

    return parse_config(load_sections(path).get(SIM_VEHICLE_SECTION), VehicleSimConfig, f"{path} [{SIM_VEHICLE_SECTION}]")
