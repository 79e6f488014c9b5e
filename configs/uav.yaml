# UAV agent (copa uav): against the simulator on this machine (copa sim vehicle), as copa demo runs it.
# Schema: uav_agent/config.py (UAVAgentConfig). Units in the field names. On a robot: deploy/uav-robot.yaml.
robot_id: uav1
ugv_id: ugv1                         # the UGV whose motion (copa/<fleet>/ugv/<id>/motion) the UAV follows
vehicle_config: vehicle.yaml         # airframe, camera, gimbal (this folder, then configs/)
perception_config: perception.yaml   # detector, calibration (calibration/sim_camera.yaml), bundle (bundle.yaml)
estimator_config: estimator.yaml
camera:
  kind: zenoh                        # frames from `copa sim vehicle` (bulk messages on copa/<fleet>/uav/uav1/camera)
  queue_size: 2
control:
  rate_hz: 100.0                     # the paper's MPC runs at ~110 Hz
  method: copa
  mpc_config: null                   # configs/mpc/copa.yaml
  reference: {kind: circle, radius_m: 1.0, rate_rad_s: 0.5, height_m: 2.0}
  ugv_history_s: 1.0
  step_budget_ms: 6.0                # OSQP's time limit: what is left of 6 ms after the linearization
  cold_step_budget_ms: 30.0          # a cold start (first state, after a hover): 8-12 ms idle, more loaded
predictor:
  kind: tcn                          # the shipped model (uav_agent/prediction/models/tcn_sim.npz)
link:
  connection: udpin:127.0.0.1:14540  # copa sim vehicle sends there (as PX4 SITL)
  link_timeout_s: 3.0
  gimbal: {kind: mavlink_v2, take_control: true}
flight:
  arm: true
  heartbeat_timeout_s: 30.0
  require_tag_before_arm: false      # the simulated UAV starts on the ground beside the UGV, where the bundle
                                     # is too foreshortened to detect: arm, take off, then find the tag
  tag_timeout_s: 20.0
  takeoff_height_m: null             # the reference's height
  prestream_s: 1.5
failsafe:
  ugv_stale_s: 0.2
  target_lost_s: 1.0
  target_lost_failsafe_s: 8.0
publish: {estimate_hz: 50.0, plan_hz: 10.0, forecast_hz: 10.0, status_period_s: 1.0}
gc:                                  # garbage collection between control cycles (common/realtime.py): a
  paced: true                        # collection in another thread stalled the setpoint stream 35-220 ms
  freeze_after_start: true
  full_every_s: 30.0                 # a full collection of the flight's heap takes 30-70 ms: while setpoints
  full_busy_every_s: 600.0           # stream, only this often
transport:
  fleet: default
  mode: peer
  listen: [tls/127.0.0.1:7448]
  connect: [tls/127.0.0.1:7446, tls/127.0.0.1:7447]   # the simulator, the UGV agent
  security:
    enabled: true
    pki_dir: ~/.copa/pki             # copa deploy certs --out ~/.copa/pki --robots ugv:ugv1 uav:uav1 sim:sim1 observer:obs1
    identity: null                   # uav/<robot_id>
telemetry:                           # Rerun: off unless --rrd / --rerun-connect (or connect / rrd here)
  rates:                             # the Python SDK's cost is per call: at 50 Hz series and 15 Hz images the
    series_hz: 20.0                  # logging thread took ~20 % of the agent's GIL time and doubled its control
    image_hz: 10.0                   # cycle on 2 cores (copa demo, circle_demo, 2026-12-15)
    scene_hz: 10.0
    path_hz: 5.0
    health_hz: 5.0
