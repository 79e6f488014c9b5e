# CoNi: relative-frame MPC with a body-fixed camera at theta = 0 (theta_dot = 0), no image cost,
# no FOV/depth constraints (the image states are decoupled from the QP).
# Tuning (by hand, issue 2): the same tracking weights as COPA so the comparison isolates the
# perception terms; see copa.yaml for units.
# Yaw: free (yaw_reference none). Facing the UGV (as CoNi-PID does) was measured worse for the
# body-fixed camera: random trials 0-2 (seed 0, 60 s) visibility 0.7-0.93 -> 0.2-0.26.
# Height floor and barrier, the envelope (world acceleration <= 3 m/s^2, speed <= 12 m/s), the
# thrust box [g - 3, 2.5 g] and the 6 ms step budget as in copa.yaml (the soft weights are the
# defaults of uav_agent/control/config.py, the same as copa.yaml's).
method: coni
horizon: 20
dt_s: 0.1
gimbal: fixed
fixed_gimbal_angle_deg: 0.0
image_cost: false
fov_constraint: false
depth_constraint: false
Q:
  position: [10.0, 10.0, 20.0]
  velocity: [1.0, 1.0, 2.0]
  tilt: 5.0
  yaw: 0.0
R:
  thrust: 0.1
  body_rate: [0.5, 0.5, 0.5]
terminal_scale: 5.0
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
