# COPA: gimbal in the MPC, image-centre cost, soft FOV + depth constraints (uav_agent/control/config.py).
# Units: position 1/m^2, velocity s^2/m^2, tilt/yaw on quaternion components, image 1/px^2,
# gimbal angle 1/rad^2; R: thrust s^4/m^2 (on T - g), rates s^2/rad^2.
# Tuning (by hand, issue 2): started from CoNi-MPC-like tracking weights, then raised the image
# weight until a 100 px offset costs about as much as 0.3 m of position error
# (10 * 0.3^2 ~ 1e-4 * 100^2); then lowered the gimbal-angle weight (0.5 -> 0.01: with 0.5 the
# camera lagged the target by ~17 px on a 1.5 m circle) and the yaw-rate / gimbal-rate weights,
# comparing RMSE and median image distance in a pure-model closed loop with a moving UGV.
# Rotorpy closed loop (issue 2, second pass), scenarios/random.yaml, trials 0-2 of seed 0, 60 s,
# scored with the paper's loss RMSE + 5 mean_px/320 + fov + 50 fail:
#   image 1e-4: median 15/5/14 px, RMSE 0.41/0.23/0.42 m
#   image 3e-4: median 8.2/3.4/7.9 px, RMSE 0.39/0.22/0.37 m  (loss 0.59)
#   image 1e-3: median 6.2/1.9/4.4 px, RMSE 0.42/0.22/0.40 m  (loss 0.57)  <- kept
# tilt_constraint is off: the paper's OCP has none, and its envelope (|q_x|,|q_y| <=
# sin(atan(a_max/g)/2), a_max = 3 m/s^2) is infeasible whenever the UGV's a_x and v*omega_z add
# up to more than 3 m/s^2 (up to ~4.2 here), so its L1 slacks sat active for seconds, OSQP hit
# its iteration cap on ~8 % of steps and the UAV lagged the target (RMSE 0.9 m vs 0.4 m without).
method: copa
horizon: 20
dt_s: 0.1
gimbal: mpc
image_cost: true
fov_constraint: true
depth_constraint: true
Q:
  position: [10.0, 10.0, 20.0]
  velocity: [1.0, 1.0, 2.0]
  tilt: 5.0
  yaw: 0.0
  image: [1.0e-3, 1.0e-3]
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
osqp:
  eps_abs: 1.0e-3
  eps_rel: 5.0e-4
  max_iter: 200
  check_termination: 5
  warm_starting: true
  polishing: false
  adaptive_rho: true
  adaptive_rho_interval: 10
  rho: 0.1
