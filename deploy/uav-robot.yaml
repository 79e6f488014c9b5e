# UAV agent on its robot (install as /etc/copa/uav.yaml; see deploy/README.md). Same schema as
# configs/uav.yaml (uav_agent/config.py); the link, the camera and the transport differ.
robot_id: uav1
ugv_id: ugv1
vehicle_config: vehicle.yaml         # your airframe, camera FOV and gimbal (copy configs/vehicle.yaml here)
perception_config: perception.yaml   # its calibration: your camera's file from OpenCV's calibration (deploy/README.md)
estimator_config: estimator.yaml
camera:
  kind: video
  source: "0"                        # /dev/video0; or a GStreamer pipeline / RTSP URL
  stamp_offset_s: 0.0                # exposure-to-delivery latency of your camera, if known
control:
  rate_hz: 100.0
  method: copa
  reference: {kind: circle, radius_m: 1.0, rate_rad_s: 0.5, height_m: 2.0}
predictor:
  kind: tcn                          # or your own: model: /etc/copa/tcn.npz (copa predictor train / export)
link:
  connection: serial:/dev/ttyTHS1:921600   # Jetson UART to the Pixhawk's TELEM2 (MAV_1_CONFIG, onboard mode)
  gimbal: {kind: mavlink_v2, take_control: true}
  signing:
    key_file: /etc/copa/mavlink.key  # 32 bytes, mode 0600; the same key on the autopilot
flight:
  arm: true                          # --no-arm: a person arms and switches to OFFBOARD
  require_tag_before_arm: true       # place the UAV where its camera sees the bundle before arming
  takeoff_height_m: null
  prestream_s: 1.5
transport:
  fleet: default
  mode: peer
  listen: []
  connect: []
  zenoh_config_file: /etc/copa/zenoh/pair-uav.json5
  security:
    enabled: true
    pki_dir: /etc/copa/pki           # ca.pem, acl.json, uav-<robot_id>.pem/.key from `copa deploy certs`
    identity: null
