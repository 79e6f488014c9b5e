# copa experiment tune: study 'coni-pid', trial 28, loss 1.20129 on 2 scenarios (seed 1000, scenarios/random.yaml, duration 60.0 s)
# A full MPC config: pass it as --weights FILE (copa experiment compare / figure8 / ablation / tune, copa demo)
method: coni-pid
horizon: 20
dt_s: 0.1
gimbal: pid
image_cost: false
fov_constraint: false
depth_constraint: false
envelope_constraint: true
height_constraint: true
envelope_vertical_m_s2: null
height_floor_m: 1.0
height_barrier_rate: 1.5
thrust_min_m_s2: null
thrust_max_m_s2: null
fixed_gimbal_angle_deg: 0.0
yaw_reference: face_target
yaw_reference_min_distance_m: 0.3
Q:
  position:
  - 40.945782518527565
  - 40.945782518527565
  - 108.58561038100981
  velocity:
  - 1.6834055144667566
  - 1.6834055144667566
  - 3.7290375347664146
  tilt: 7.739823815646093
  yaw: 32.59512171044565
  image:
  - 0.0
  - 0.0
  gimbal_angle: 0.0
R:
  thrust: 0.0479188883071317
  body_rate:
  - 2.8541644719996815
  - 2.8541644719996815
  - 0.0621102797490162
  gimbal_rate: 0.5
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
  adaptive_rho_interval: 10
  rho: 0.1
  sigma: 1.0e-06
  alpha: 1.6
  check_dualgap: false
  verbose: false
pid:
  kp: 2.6751995297447926
  ki: 0.06976067521462224
  kd: 0.005553352355879955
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
