# Simulator (sim/). Units are in the field names; angles in degrees at this edge.
# The robots' geometry and envelope are in vehicle.yaml. Schema: sim/config.py (SimConfig).
rates:
  controller_hz: 100.0          # controllers run at 100 Hz of simulated time
  ugv_motion_hz: 50.0           # UGV (v_x, a_x, omega_z) messages
  physics_dt_s: 0.01            # plant step; must divide the controller period
quadrotor:                      # rotorpy Multirotor, cmd_ctbr; mass and T/W from vehicle.yaml
  arm_length_m: 0.25            # 500-size X frame
  inertia_kg_m2: [0.030, 0.030, 0.055]   # Hummingbird's scaled by m d^2 (x4 mass, x2.16 d^2)
  k_eta_N_per_rad2_s2: 2.0e-5   # -> rotor_speed_max 783 rad/s for 2.5 m g, hover 495 rad/s
  k_m_Nm_per_rad2_s2: 4.9e-7    # k_m / k_eta = 0.0245 m as the Hummingbird
  k_d_kg_per_rad: 1.0e-4        # rotor H-force drag
  k_z_kg_per_rad: 1.5e-4        # induced inflow
  k_h_kg_per_m: 1.0e-3          # translational lift
  c_drag_N_per_m2_s2: [1.1e-2, 1.1e-2, 2.2e-2]   # parasitic drag (Hummingbird's x d^2 ratio)
  motor_time_constant_s: 0.02   # tau_m
  rate_gain_per_s: 25.0         # k_w: measured body-rate 63 % time 0.049 s, 5 % overshoot
  aero: true
  integrator:
    kind: rk4                   # rk4 | rk4_rotorpy | solve_ivp (see sim/quadrotor.py)
    substeps: 2                 # 5 ms RK4 steps: ~0.1 ms per 10 ms control step
    rate_loop_per_substep: true # rotorpy's rate loop at 200 Hz
    method: RK45                # solve_ivp only
    rtol: 1.0e-3
    atol: 1.0e-6
gimbal:
  time_constant_s: 0.03         # pitch servo lag; range and rate limits in vehicle.yaml
measurement:                    # what the controller receives (1 sigma, white), paper: 3.4 cm pose RMSE
  position_sigma_m: 0.02
  velocity_sigma_m_s: 0.05
  attitude_sigma_deg: 0.3
  image_sigma_px: 1.0
  gimbal_sigma_deg: 0.2
  pose_latency_s: 0.02
  image_latency_s: 0.02
  gimbal_latency_s: 0.0
ugv_motion:                     # UGV motion messages at rates.ugv_motion_hz
  source: truth                 # truth (+ the sigmas below) | odometry (the UGV agent's estimator on the encoders)
  odometry_preroll_s: 1.0       # odometry: estimator run-in on the initial motion before t = 0
  v_x_sigma_m_s: 0.02
  a_x_sigma_m_s2: 0.1
  omega_z_sigma_rad_s: 0.01
  latency_s: 0.02
  history_s: 1.0
encoders:
  tick_jitter_sigma: 0.5        # ticks per read, non-accumulating
  slip_sigma: 0.002             # relative, per wheel-angle increment
autopilot:                      # tags perception: the autopilot's attitude and gyro over MAVLink
  attitude_sigma_deg: 0.3       # per axis on q_W_B (EKF2 roll/pitch: a few tenths of a degree)
  rate_sigma_rad_s: 0.005       # per axis, body rates
  latency_s: 0.01               # MAVLink + autopilot delay, rounded to controller periods
limits:
  out_of_range_m: 5.0           # horizontal UAV-UGV distance that ends a trial (paper)
  min_height_m: 0.0             # UAV below the ground: crashed
render:                         # simulated camera (sim/render); schema sim/config.py RenderConfig
  rate_hz: 30.0                 # frames per simulated second, on average (captured on controller steps)
  latency_s: 0.03               # capture (mid-exposure) -> delivery, rounded to controller steps
  latency_jitter_s: 0.0         # uniform +- jitter on the latency (frames stay in order)
  encoding: mono8               # mono8 | bgr8 (grey in three channels)
  scene_seed: 0                 # ground and clutter layout
  map_step_px: 8                # ground map, haze and sky on an 8 px grid, interpolated (the UGV is always per pixel); 1, 4, 8, 16
  ground_downsample: 2          # ground, haze and sky at half resolution, upsampled (~40 % less time than 1); the UGV is always full resolution
  exposure:
    exposure_time_s: 0.004      # shutter: sets the motion-blur length
    gain: 1.0                   # output DN per scene DN
    drift_sigma: 0.08           # slow auto-exposure wander, 1 sigma of log gain (~8 %)
    drift_time_constant_s: 4.0
    step_rate_hz: 0.05          # sudden exposure changes, one per 20 s on average
    step_sigma: 0.25            # 1 sigma of the log-gain level after a step (~25 %)
  noise:                        # sigma^2 = read^2 + shot * I (DN); saturated pixels carry none
    read_sigma_dn: 1.5
    shot_dn: 0.06               # at I = 128: sigma ~ 3.1 DN
    bank_frames: 4              # N(0,1) drawn once, a random window per frame
  blur:                         # line kernel along the image motion, length = image speed x exposure
    enabled: true
    min_length_px: 0.5
    max_length_px: 64.0
  optics:
    psf_sigma_px: 0.5           # Gaussian lens blur, px; 0 = off
    mip_bias: 0.0               # texture pyramid level offset, octaves (+ = blurrier)
    ugv_supersample: 2          # the UGV sampled on 2 x 2 sub-pixels, each at its own footprint's level, box-averaged:
                                # one sample of a pixel-sized level blurred the print ~1.7x more than a pixel's area
                                # does (4-5 m: edge fits failed, positions off by up to 55 cm; tests/perception/
                                # test_rendered_accuracy.py)
    ugv_supersample_min_footprint_m: 0.01  # ... where a pixel covers >= 1 cm of the print (~2.4 m and farther here):
                                # nearer, the cells span >= 6 px and the extra blur is lost in the PSF; cost ~4x the box
  ground:                       # plane z = 0 of W: seamless procedural tile (fractal noise, 2 materials, grain, seams)
    tile_px: 2048               # 20.48 m tile at 1 cm
    m_per_px: 0.01
    mean_dn: 115.0
    structure_dn: 18.0
    structure_scale_m: 2.0
    material_dn: 22.0
    material_scale_m: 3.0
    grain_dn: 6.0
    grain_scale_m: 0.015
    seams_per_100m2: 4.0
  clutter:                      # flat static objects on the ground; decoys never decode as tags
    per_100m2: 5.0
    size_m: [0.15, 0.9]
    decoy_fraction: 0.2
  ugv:
    plate_size_m: [0.9, 0.7]    # dark top plate around the bundle, along x_N, y_N
    plate_dn: 50.0
    bundle_black_dn: 22.0       # printed black
    bundle_white_dn: 205.0      # printed white
  sky:
    horizon_dn: 225.0
    zenith_dn: 180.0
    gradient_elevation_deg: 15.0  # sky brightness from horizon to zenith: 63 % of the way at this elevation
    haze_start_m: 25.0          # aerial haze beyond this distance
    haze_visibility_m: 300.0
