"""The UAV agent's MAVLink 2 link to a PX4 autopilot (README: sim/vehicle/README.md, module docs).

- ``link``: ``FlightControllerLink`` / ``MavlinkLink`` / ``make_link`` (receive thread, commands,
  parameters, setpoints, health, counters);
- ``gimbal``: ``GimbalDriver`` / ``MavlinkGimbalV2`` / ``ServoGimbal`` / ``make_gimbal``;
- ``frames``: NED/FRD <-> W (ENU) / B (FLU), thrust normalization, gimbal-angle mapping (pure);
- ``px4``: PX4 custom modes, parameter encoding, command results;
- ``signing``: MAVLink 2 signing (key file, timestamp persistence, replay / allow-list checks);
- ``config``: ``MavlinkLinkConfig`` (``configs/mavlink.yaml``, section ``link``).

Importing this package imports pymavlink in MAVLink 2 mode (``_pymavlink``).
"""

from uav_agent.mavlink.config import MavlinkLinkConfig, load_link_config, parse_connection
from uav_agent.mavlink.errors import LinkError, SigningKeyError
from uav_agent.mavlink.link import CommandResult, FlightControllerLink, MavlinkLink, make_link

__all__ = ["CommandResult", "FlightControllerLink", "LinkError", "MavlinkLink", "MavlinkLinkConfig",
           "SigningKeyError", "load_link_config", "make_link", "parse_connection"]
