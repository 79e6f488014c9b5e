# CoNi-PID: CoNi for flight plus an independent visual-servo PID on the gimbal acting on v_I
# (theta_dot = -(kp e + ki int e + kd de/dt), e = atan(v_I / f_y) rad), anti-windup.
# Tuning (by hand, issue 2): CoNi's tracking weights; kp set for a ~0.25 s closed-loop time
# constant of the pitch error (well inside the 180 deg/s rate limit), small ki against a steady
# lag on a circling target, kd with a 50 ms filter against measurement noise. With a free yaw the pitch error is small (median |v_I| ~11 px) but the
# image distance (~90 px) is the lateral u_I, which a pitch-only gimbal cannot correct; so the
# CoNi flight MPC of this baseline yaws toward the UGV (yaw_reference: face_target, yaw 5.0),
# which puts the target in the gimbal's pitch plane: on random trials 0-2 (seed 0, 60 s) the
# median image distance went 94/89/94 px -> 50/18/48 px and the visibility 0.90-0.96 -> 0.91-1.0.
# (CoNi and CoNi-POI keep a free yaw: for their body-fixed camera facing the UGV was worse,
# visibility 0.7-0.9 -> 0.2-0.25, see their files.)
# Height floor and barrier, the envelope (world acceleration <= 3 m/s^2, speed <= 12 m/s), the
# thrust box [g - 3, 2.5 g] and the 6 ms step budget as in copa.yaml (the soft weights are the
# defaults of uav_agent/control/config.py, the same as copa.yaml's).
method: coni-pid
yaw_reference: face_target
horizon: 20
dt_s: 0.1
gimbal: pid
image_cost: false
fov_constraint: false
depth_constraint: false
Q:
  position: [10.0, 10.0, 20.0]
  velocity: [1.0, 1.0, 2.0]
  tilt: 5.0
  yaw: 5.0
R:
  thrust: 0.1
  body_rate: [0.5, 0.5, 0.5]
terminal_scale: 5.0
pid:
  kp: 4.0
  ki: 0.5
  kd: 0.05
  integral_limit_rad_s: 0.5
  derivative_filter_s: 0.05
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
