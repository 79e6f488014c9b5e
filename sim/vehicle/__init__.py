"""The simulator as a PX4 vehicle over MAVLink 2 / UDP (``copa sim vehicle``; README.md here).

- ``node``: ``SimVehicleNode`` (real-time loop, UGV over Zenoh, ``frame_sinks`` camera hook), ``main``;
- ``vehicle``: ``SimVehicle`` (plant + gimbal behind PX4's messages, parameters, streams), ``WorldState``;
- ``commander``: PX4's mode / arming / offboard-failsafe rules; ``autopilot``: its own flight;
- ``endpoint``: the UDP socket, peers and signing; ``config``: ``VehicleSimConfig``.
"""
