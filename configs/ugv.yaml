# UGV agent (ugv_agent/): wheel odometry published over Zenoh. Schema: ugv_agent/config.py.
# Units in the field names. Geometry (wheel radius, track width, ticks/rev) is NOT repeated here:
# it comes from the shared VehicleConfig named by vehicle_config.
robot_id: ugv1
vehicle_config: vehicle.yaml      # relative to this file's folder, then configs/
publish_rate_hz: 50.0             # motion estimates per second
status_period_s: 1.0              # AgentStatus on copa/<fleet>/ugv/<id>/status
stale_after_s: 0.1                # estimate invalid when the newest reading is older than this
min_encoder_rate_fraction: 0.5    # ... or when readings arrive at less than half of odometry.sample_rate_hz
encoder:
  kind: sim                       # sim: ticks from `copa sim ugv` over Zenoh
  queue_size: 64
  # On a robot:
  # kind: serial
  # port: /dev/ttyACM0            # or any pyserial URL
  # baudrate: 115200
  # counter_bits: 32
plausibility:                     # encoder readings against the envelope (vehicle.yaml ugv:), ugv_agent/plausibility.py
  speed_margin: 1.5               # wheel speed <= 1.5 (speed_max + yaw_rate_max track/2)
  accel_margin: 3.0               # wheel accel <= 3 (accel_max + yaw accel track/2) + tick noise
  quantization_ticks: 2.0
  max_stamp_future_s: 0.25        # a reading stamped further ahead of this machine's clock is rejected
  max_stamp_age_s: 1.0
  reanchor_after: 3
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
  listen: [tls/127.0.0.1:7447]    # loopback only; on a robot: deploy/ugv-robot.yaml + deploy/zenoh/pair-ugv.json5
  connect: [tls/127.0.0.1:7446]   # the simulator (`copa sim ugv` listens there by default)
  listen_all_interfaces: false    # a wildcard listener (0.0.0.0, [::]) is refused unless true
  gossip_scouting: true           # multicast scouting is always off
  zenoh_config_file: null
  security:                       # TLS + mutual authentication + access control (common/security.py)
    enabled: true
    pki_dir: ~/.copa/pki          # `copa deploy certs --out ~/.copa/pki --robots ugv:ugv1 sim:sim1 observer:obs1`
    identity: null                # null: ugv/<robot_id> (certificate ugv-<robot_id>.pem, key .key)
    verify_name_on_connect: true  # the server's certificate must name the host connected to
