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
#   image 1e-3: median 6.2/1.9/4.4 px, RMSE 0.42/0.22/0.40 m  (loss 0.57)  <- kept until issue 11
# Out-of-FOV trials (issue 11, third pass; compare seed 0, 30 trials, truth, ZOH, 120 s): with
# image 1e-3 and the soft FOV rows at the image border COPA lost trials 8 and 15 (28/30, RMSE
# 0.82 m). Each loss is the UAV passing nearly over the UGV while the UGV accelerates and turns:
# the bearing then moves faster than a 1 rad/s yaw can follow, u_I runs to the border with every
# body rate saturated, and the horizon's constant-velocity forecast does not see it coming.
# One knob at a time fixed some and lost others:
#   yaw_rate R 0.05: 15 kept, 8 lost      fov_l1 10: both lost      fov_margin_px 40 or 80: 8 lost
#   image 2e-3 or 3e-3 alone: 8, 15 kept, 27 lost (29/30)   image 2e-3 + margin 80: 21 lost (29/30)
#   image 3e-3 + fov_margin_px 80: 30/30, RMSE 0.88 m, median 2 px, UAV envelope windows over
#     26.7 % (25.5 % before)  <- kept
# fov_margin_px: the soft FOV rows bound |u_I|, |v_I| 80 px inside the border, a buffer for what
# the forecast misses (the hard limit, the border itself, is what Out-of-FOV scores).
# Hard and soft (issue 11; uav_agent/control/README.md has the rows):
#   hard: dynamics, thrust in [g - 3, 2.5 g] m/s^2 (the airframe's thrust-to-weight: holding
#         height while tilted needs more than the old cap g + 3), |body rates| <= 1 rad/s, gimbal
#         rate and angle (met in the QP's own solution to ~1e-4 rad: the rows are unit-scaled).
#   soft (exact penalty l1 s + quad s^2, each can be infeasible from the measured state):
#         FOV, depth; height floor p_z >= 1 m and the height barrier (vertical thrust >= ~g when
#         the floor is near), weighted far above tracking: a UAV that falls behind gives up
#         distance, not height; the paper's envelope for every method: world acceleration <= 3
#         m/s^2 (horizontal octagon + vertical) and world speed <= 12 m/s.
# The envelope's weight trades tracking for acceleration (compare trials 0-5 of seed 0, truth
# UGV motion, 120 s; ablation crash trials 7/87/123/179, ZOH, odometry; untimed, 2-core box):
#   no envelope (old thrust cap g + 3): compare RMSE 0.34 m, 5/6 (one Out-of-FOV), windows
#        > 3.5 m/s^2 12.8 %, peak 10.4 m/s^2; crash trials: 4 crashes
#   accel_l1 3:  compare RMSE 0.40, 6/6, > 3.5: 10.5 %, peak 12.2; crash trial 87 Out-of-FOV
#   accel_l1 5, quad 10: compare RMSE 0.65, 6/6, > 3.5: 10.5 %, peak 8.6; 87 Out-of-FOV
#   accel_l1 30, quad 5: compare RMSE 0.86, 6/6, > 3.5: 9.7 %, peak 8.3; crash trials 4/4  <- kept
# (the UGV itself exceeds 3 m/s^2 in ~15 % of the windows, turning at its grip limit while
# accelerating; the relative circle adds up to ~1.7 m/s^2 on top, so the reference is not
# reachable within the envelope and the fraction above 3.5 m/s^2 stays near 10 % whatever the
# weight). accel_l1 100 kept the envelope tighter still and lost trial 87 Out-of-Range (5 m
# behind). The old tilt_constraint (|q_x|, |q_y| bound) is gone: the envelope rows replace it.
# disturbance (offset-free tracking against drag) is off, as in every result in docs/results but one:
# on (configs/mpc/offset_free/copa.yaml), compare seed 0: 30/30, RMSE 0.88 -> 0.61 m, envelope windows
# over 26.7 -> 30.7 % (uav_agent/control/README.md, 'Offset-free tracking').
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
soft:                  # per unit of violation (and its square) per stage
  fov_l1: 2.0          # px
  fov_quad: 1.0e-3
  depth_l1: 200.0      # m
  depth_quad: 100.0
  floor_l1: 2000.0     # m below height_floor_m
  floor_quad: 1000.0
  barrier_l1: 500.0    # m/s^2 below the height barrier
  barrier_quad: 50.0
  accel_l1: 30.0       # m/s^2 beyond the envelope
  accel_quad: 5.0
  speed_l1: 30.0       # m/s above 12 m/s
  speed_quad: 5.0
height_floor_m: 1.0          # reference height 2 m
height_barrier_rate: 1.5     # 1/s
step_budget_ms: null         # no wall-clock limit here (trials are deterministic whatever the load); the UAV
                             # agent sets 6 ms of its 10 ms period (configs/uav.yaml control.step_budget_ms)
osqp:                        # tolerances of the unit-scaled QP (uav_agent/control/scaling.py)
  eps_abs: 1.0e-3
  eps_rel: 5.0e-4
  max_iter: 200
  check_termination: 5
  warm_starting: true
  polishing: false
  adaptive_rho: true
  adaptive_rho_interval: 25   # 10 -> 25 (issue 11): circle_demo closed loop iterations p99 65 -> 35,
  rho: 0.1                    # step p99 2.2 -> 1.3 ms; trial 123 p90 85 -> 70 (CoNi-POI keeps 10: 35 -> 95)
