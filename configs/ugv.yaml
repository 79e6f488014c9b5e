# UGV agent (ugv_agent/): wheel odometry published over Zenoh. Schema: ugv_agent/config.py.
# Units in the field names. Geometry (wheel radius, track width, ticks/rev) is NOT repeated here:
# it comes from the shared VehicleConfig named by vehicle_config.
robot_id: ugv1
vehicle_config: vehicle.yaml      # relative to this file's folder, then configs/
publish_rate_hz: 50.0             # motion estimates per second
status_period_s: 1.0              # AgentStatus on copa/<fleet>/ugv/<id>/status
stale_after_s: 0.1                # estimate invalid when the newest reading is older than this
encoder:
  kind: sim                       # sim: ticks from `copa sim ugv` over Zenoh
  queue_size: 64
  # On a robot:
  # kind: serial
  # port: /dev/ttyACM0            # or any pyserial URL
  # baudrate: 115200
  # counter_bits: 32
odometry:
  sample_rate_hz: 50.0            # encoder reading rate the filters are designed for
  accel_cutoff_hz: 5.0            # Butterworth low-pass of d(v_x)/dt
  accel_filter_order: 2
  speed_cutoff_hz: null           # v_x raw (a low-pass only adds lag)
  yaw_rate_cutoff_hz: 8.0         # omega_z low-pass (halves tick quantization noise)
  rate_filter_order: 2
  accel_warmup_s: 0.5
  max_gap_s: 0.2
transport:
  fleet: default
  mode: peer
  listen: [tcp/127.0.0.1:7447]    # on a robot: deploy/zenoh/pair-ugv.json5 (zenoh_config_file)
  connect: [tcp/127.0.0.1:7446]   # the simulator (`copa sim ugv` listens there by default)
  multicast_scouting: false
  gossip_scouting: true
  zenoh_config_file: null
