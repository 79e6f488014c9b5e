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
