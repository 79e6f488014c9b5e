# UAV agent on its robot (install as /etc/copa/uav.yaml; steps in deploy/README.md, section "The UAV").
# Same schema as configs/uav.yaml (uav_agent/config.py); the link, the camera, the flight policy and
# the transport differ. Relative file names resolve in this file's folder, then in configs/.
robot_id: uav1
ugv_id: ugv1
vehicle_config: vehicle.yaml         # your airframe, camera (width/height = the calibration's) and gimbal limits
perception_config: perception.yaml   # names the calibration (your camera's, from OpenCV: deploy/README.md) and bundle.yaml
estimator_config: estimator.yaml
camera:
  kind: video
  source: "0"                        # /dev/video0; or a GStreamer pipeline / RTSP URL
  width_px: 640                      # request the size the calibration was made at (the agent refuses others)
  height_px: 480
  fps: 30.0
  stamp_offset_s: 0.0                # exposure-to-delivery latency of your camera, if known (s)
control:
  rate_hz: 100.0
  method: copa
  reference: {kind: circle, radius_m: 1.0, rate_rad_s: 0.5, height_m: 2.0}
predictor:
  kind: tcn                          # or your own: model: /etc/copa/tcn.npz (copa predictor train / export)
link:
  connection: serial:/dev/ttyTHS1:921600   # Jetson UART to the Pixhawk's TELEM2 (MAV_1_CONFIG = TELEM 2, MAV_1_MODE = Onboard)
  gimbal: {kind: mavlink_v2, take_control: true}   # PX4 as gimbal manager (MNT_MODE_IN = 4); or kind: servo
  signing:
    key_file: /etc/copa/mavlink.key  # 32 bytes, mode 0600, owned by copa; the same key on the autopilot
    timestamp_file: /var/lib/copa/mavlink.timestamp   # writable (the unit's StateDirectory); /etc/copa is read-only
flight:
  # false: a person arms, takes off and switches to OFFBOARD (RC or ground station); the agent
  # streams setpoints once it sees the bundle, follows while the vehicle is in OFFBOARD and waits
  # again when the pilot takes it back. This is the policy for a service started at boot: with
  # true the agent arms and takes off by itself as soon as it sees the bundle -- after every boot
  # and every restart of the service. Set true only for a service you start by hand per flight.
  arm: false
  heartbeat_timeout_s: 60.0          # the autopilot may boot after the companion computer
  require_tag_before_arm: true       # arm: true only: place the UAV where its camera sees the bundle first
  tag_timeout_s: 36000.0             # wait (up to 10 h) for a first detection: the pilot flies it into view
  takeoff_height_m: null             # the reference's height
  prestream_s: 1.5                   # PX4 needs a setpoint stream before OFFBOARD (>= 1 s)
  land_on_exit: true                 # SIGTERM (systemctl stop/restart) while flying: send AUTO.LAND before exiting
failsafe:
  max_offboard_loss_timeout_s: 1.0   # refuse to fly with COM_OF_LOSS_T above this (s)
transport:
  fleet: default
  mode: peer
  listen: []
  connect: []
  zenoh_config_file: /etc/copa/zenoh/pair-uav.json5
  security:
    enabled: true
    pki_dir: /etc/copa/pki           # ca.pem, acl.json, uav-<robot_id>.pem/.key from `copa deploy certs`
    identity: null                   # uav/<robot_id>
telemetry:                           # Rerun: off unless --rrd / --rerun-connect (or connect / rrd here)
  rates:                             # the Python SDK's cost is per call: at 50 Hz series and 15 Hz images the
    series_hz: 20.0                  # logging thread took ~20 % of the agent's GIL time and doubled its control
    image_hz: 10.0                   # cycle on 2 cores (copa demo, circle_demo, 2026-12-15)
    scene_hz: 10.0
    path_hz: 5.0
    health_hz: 5.0
gc:                                  # garbage collection between control cycles (common/realtime.py)
  paced: true
  freeze_after_start: true
  full_every_s: 30.0
  full_busy_every_s: 600.0
