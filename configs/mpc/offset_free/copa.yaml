# COPA's hand-tuned config (configs/mpc/copa.yaml, whose comments say how it was tuned) with offset-free
# tracking on: the UAV's unmodelled acceleration (drag) estimated and carried over the horizon
# (uav_agent/control/README.md, 'Offset-free tracking'). Not the default: every result in docs/results but
# compare_offset_free was made without it. Use: --weights copa=configs/mpc/offset_free/copa.yaml
method: copa
horizon: 20
dt_s: 0.1
gimbal: mpc
image_cost: true
fov_margin_px: 80.0
fov_constraint: true
depth_constraint: true
Q:
  position: [10.0, 10.0, 20.0]
  velocity: [1.0, 1.0, 2.0]
  tilt: 5.0
  yaw: 0.0
  image: [3.0e-3, 3.0e-3]
  gimbal_angle: 0.01
R:
  thrust: 0.1
  body_rate: [0.5, 0.5, 0.2]
  gimbal_rate: 0.1
terminal_scale: 5.0
soft:
  fov_l1: 2.0
  fov_quad: 1.0e-3
  depth_l1: 200.0
  depth_quad: 100.0
  floor_l1: 2000.0
  floor_quad: 1000.0
  barrier_l1: 500.0
  barrier_quad: 50.0
  accel_l1: 30.0
  accel_quad: 5.0
  speed_l1: 30.0
  speed_quad: 5.0
height_floor_m: 1.0
height_barrier_rate: 1.5
step_budget_ms: null
osqp:
  eps_abs: 1.0e-3
  eps_rel: 5.0e-4
  max_iter: 200
  check_termination: 5
  warm_starting: true
  polishing: false
  adaptive_rho: true
  adaptive_rho_interval: 25
  rho: 0.1
disturbance:
  enabled: true
  time_constant_s: 3.0
