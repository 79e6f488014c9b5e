# CoNi-POI: CoNi plus PAMPC's point-of-interest cost on the projected target (the image states
# u_I, v_I, reference: image centre), camera fixed at 0 deg, no FOV constraints.
# Tuning (by hand, issue 2): CoNi's tracking weights. Image weight chosen for the paper's loss
# RMSE + 5 mean_px/320 + fov + 50 fail on rotorpy random trials 0-2 (seed 0, 60 s):
#   1e-4 (COPA's old value): 2-3 of 3 trials crash or go Out-of-Range (the centring pull makes
#        the UAV tilt, the target leaves the body-fixed FOV, the pixel linearization far outside
#        the image stalls the QP) -> loss > 30
#   3e-5: 1 of 3 fails; 1e-5: 0 fail, all Out-of-FOV, median ~73 px, RMSE 0.2-0.3 m  <- kept
# OSQP: adaptive rho from 0.1 as the other methods (issue 11). Issue 2 fixed rho at 0.2 because
# adaptive rho collapsed to ~1e-4 after a bad warm start on the old Ruiz-scaled QP; on the
# unit-scaled QP fixed 0.2 is the slow one: random trial 0 (seed 0, truth) hit the 200-iteration
# cap on most steps of its first 2 s (cold start 3525 iterations), with adaptive rho p50/p90/p99
# 25/35/125 iterations (cold start 145), and with the 6 ms budget the fixed rho lost all 6
# compare trials 0-5 Out-of-Range within 2-6 s.
# Yaw: free (yaw_reference none). Facing the UGV (as CoNi-PID does) was measured worse for the
# body-fixed camera: random trials 0-2 (seed 0, 60 s) visibility 0.7-0.93 -> 0.2-0.26.
# Height floor and barrier, the envelope (world acceleration <= 3 m/s^2, speed <= 12 m/s), the
# thrust box [g - 3, 2.5 g] and the 6 ms step budget as in copa.yaml (the soft weights are the
# defaults of uav_agent/control/config.py, the same as copa.yaml's).
method: coni-poi
horizon: 20
dt_s: 0.1
gimbal: fixed
fixed_gimbal_angle_deg: 0.0
image_cost: true
fov_constraint: false
depth_constraint: false
Q:
  position: [10.0, 10.0, 20.0]
  velocity: [1.0, 1.0, 2.0]
  tilt: 5.0
  yaw: 0.0
  image: [1.0e-5, 1.0e-5]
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
