# MAVLink 2 to PX4. Schemas: uav_agent/mavlink/config.py (link), sim/vehicle/config.py (sim_vehicle).
# Units in the field names; see sim/vehicle/README.md.
link:                                    # the UAV agent's link to the autopilot (onboard computer side)
  connection: udpin:127.0.0.1:14540      # PX4 SITL / copa sim vehicle; robot: serial:/dev/ttyTHS1:921600
  source_system: 1                       # PX4's companion shares the vehicle's system id
  source_component: 191                  # MAV_COMP_ID_ONBOARD_COMPUTER
  target_system: 0                       # 0 = the first autopilot heard
  heartbeat_period_s: 1.0                # our HEARTBEAT (MAV_TYPE_ONBOARD_CONTROLLER)
  link_timeout_s: 3.0                    # no autopilot heartbeat this long: link lost
  command_timeout_s: 1.0                 # per attempt; COMMAND_ACK
  command_retries: 2
  param_timeout_s: 1.0
  param_retries: 2
  message_rates_hz:                      # requested with MAV_CMD_SET_MESSAGE_INTERVAL after the first heartbeat
    ATTITUDE_QUATERNION: 100.0           # the attitude the agent reads, at the controller's rate
    GIMBAL_DEVICE_ATTITUDE_STATUS: 50.0  # PX4 streams it at 1 Hz on the onboard link
    ATTITUDE: 0.0                        # 0 stops a stream the agent does not read: each frame costs
    HIGHRES_IMU: 0.0                     # a Python parse (and serial bandwidth on a robot)
    GLOBAL_POSITION_INT: 0.0
  gimbal:
    kind: mavlink_v2                     # mavlink_v2 (GIMBAL_MANAGER_SET_PITCHYAW) | servo (MAV_CMD_DO_SET_ACTUATOR)
    gimbal_device_id: 0
    manager_component: 1
    take_control: true
  # signing:                             # MAVLink 2 signing (the vehicle must hold the same key)
  #   key_file: /etc/copa/mavlink.key    # 32 bytes (raw or 64 hex digits), mode 0600
sim_vehicle:                             # copa sim vehicle
  endpoint:
    listen_host: 127.0.0.1
    listen_port: 14580                   # PX4 SITL: mavlink start -u 14580 -o 14540 -m onboard
    send_to_host: 127.0.0.1
    send_to_port: 14540
    system_id: 1
    component_id: 1
  params:                                # PX4 names and defaults, except COM_OBL_RC_ACT (see README)
    COM_OF_LOSS_T: 1.0
    COM_OBL_RC_ACT: 4                    # Land (after COM_FAIL_ACT_T s of hold)
    COM_FAIL_ACT_T: 5.0
    COM_DISARM_LAND: 2.0
    COM_DISARM_PRFLT: 10.0
    MIS_TAKEOFF_ALT: 2.5
  start: ground                          # ground | air
  ugv_start: immediately                 # immediately | offboard
  frame_rate_hz: 30.0                    # camera hook (SimVehicleNode.frame_sinks)
