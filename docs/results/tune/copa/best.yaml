# copa experiment tune: study 'copa', trial 22, loss 0.639656 on 2 scenarios (seed 1000, scenarios/random.yaml, duration 60.0 s)
# A full MPC config: pass it as --weights FILE (copa experiment compare / figure8 / ablation / tune, copa demo)
method: copa
horizon: 20
dt_s: 0.1
gimbal: mpc
image_cost: true
fov_constraint: true
depth_constraint: true
envelope_constraint: true
height_constraint: true
envelope_vertical_m_s2: null
height_floor_m: 1.0
height_barrier_rate: 1.5
thrust_min_m_s2: null
thrust_max_m_s2: null
fixed_gimbal_angle_deg: 0.0
yaw_reference: none
yaw_reference_min_distance_m: 0.3
Q:
  position:
  - 81.16572138338967
  - 81.16572138338967
  - 11.64281905982793
  velocity:
  - 2.667619746142021
  - 2.667619746142021
  - 2.1076682917770393
  tilt: 1.0373464037464886
  yaw: 0.0
  image:
  - 0.0010401618410221746
  - 0.005822676236544799
  gimbal_angle: 0.05395074678258299
R:
  thrust: 0.28325850087662086
  body_rate:
  - 0.08848970391221786
  - 0.08848970391221786
  - 1.1649702239527553
  gimbal_rate: 0.3556675317265651
terminal_scale: 5.0
soft:
  fov_l1: 2.0
  fov_quad: 0.001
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
units:
  position_m: 1.0
  velocity_m_s: 1.0
  quaternion: 1.0
  gimbal_angle_rad: 0.1
  thrust_m_s2: 9.81
  body_rate_rad_s: 1.0
  gimbal_rate_rad_s: 1.0
  depth_m: 1.0
  height_m: 1.0
  accel_m_s2: 3.0
  speed_m_s: 10.0
osqp:
  eps_abs: 0.001
  eps_rel: 0.0005
  max_primal_residual: 0.05
  eps_prim_inf: 0.0001
  eps_dual_inf: 0.0001
  max_iter: 200
  check_termination: 5
  warm_starting: true
  polishing: false
  adaptive_rho: true
  adaptive_rho_interval: 25
  rho: 0.1
  sigma: 1.0e-06
  alpha: 1.6
  check_dualgap: false
  verbose: false
pid:
  kp: 4.0
  ki: 0.5
  kd: 0.05
  integral_limit_rad_s: 0.5
  derivative_filter_s: 0.05
step_budget_ms: null
ugv_speed_extrapolation_s: 0.1
init_iterations: 3
cold_max_iter: 4000
max_shift_fallbacks: 5
hover_level_gain: 3.0
accept_max_iter: false
image_clip_px: 2000.0
codegen: true
