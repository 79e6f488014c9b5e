# CoNi-POI: CoNi plus PAMPC's point-of-interest cost on the projected target (the image states
# u_I, v_I, reference: image centre), camera fixed at 0 deg, no FOV constraints.
# Tuning (by hand, issue 2): CoNi's tracking weights; image weight as COPA's (a larger one makes
# the UAV tilt away from its reference, the conflict the paper describes).
method: coni-poi
horizon: 20
dt_s: 0.1
gimbal: fixed
fixed_gimbal_angle_deg: 0.0
image_cost: true
fov_constraint: false
depth_constraint: false
tilt_constraint: true
Q:
  position: [10.0, 10.0, 20.0]
  velocity: [1.0, 1.0, 2.0]
  tilt: 5.0
  yaw: 0.0
  image: [1.0e-4, 1.0e-4]
R:
  thrust: 0.1
  body_rate: [0.5, 0.5, 0.5]
terminal_scale: 5.0
osqp:
  eps_abs: 1.0e-3
  eps_rel: 1.0e-3
  max_iter: 200
  check_termination: 5
  warm_starting: true
  polishing: false
  adaptive_rho: true
  adaptive_rho_interval: 10
  rho: 0.1
