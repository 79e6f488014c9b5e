"""pymavlink, imported once for MAVLink 2.

pymavlink picks the wire protocol from the ``MAVLINK20`` environment variable when ``mavutil`` is
first imported (without it messages are MAVLink 1 and signing is unavailable), so it is set here,
before the import; if ``mavutil`` was imported earlier without it, the dialect is reloaded.
Everything in this package imports ``mavutil`` / ``mavlink`` from here.
"""

from __future__ import annotations

import os

os.environ["MAVLINK20"] = "1"

from pymavlink import mavutil  # noqa: E402

if mavutil.mavlink.WIRE_PROTOCOL_VERSION != "2.0":  # imported before us without MAVLINK20
    mavutil.set_dialect(mavutil.current_dialect)
if mavutil.mavlink.WIRE_PROTOCOL_VERSION != "2.0":  # pragma: no cover - broken install
    raise ImportError("pymavlink did not load a MAVLink 2 dialect")

mavlink = mavutil.mavlink

__all__ = ["mavutil", "mavlink"]
