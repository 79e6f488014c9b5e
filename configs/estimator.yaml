# Relative-state estimator (uav_agent/estimation): an error-state EKF on common/model.py's f_Psi.
# Schema: uav_agent/estimation/config.py (EstimatorConfig). Units are in the field names;
# angles in degrees at this edge. Noise densities (*_per_rt_hz) are 1-sigma per sqrt(Hz).
accel_bias: true              # 3 states, m/s^2 in N: drag and hover-thrust mismatch; a 1 s dropout drifts
                              # 0.7 m without it, 0.15 m with it (README.md: measured)
frame_angular_acceleration: true  # the -beta x p term f_Psi omits, as a velocity jump where Omega_N steps:
                              # a dropout while the UGV starts turning drifts 0.56 m without it, 0.19 m with
delayed_update: linear        # linear: a late measurement's correction reaches the later nodes through
                              # their stored Jacobians (~2.5x cheaper); refilter: re-propagate and re-fuse
                              # them (exact EKF). Same accuracy here (tests/estimation: README.md)
history_s: 0.3                # measurements stamped further back are rejected: camera latency is 30-80 ms
max_future_s: 0.1             # stamps up to this far ahead of the last predict wait for it (async arrival)
node_merge_s: 0.001           # stamps closer than this share a history node: 1 ms of 3 m/s is 3 mm
max_step_s: 0.02              # a predict longer than this is integrated in several RK4 steps
max_nodes: 400                # bound on the history (0.3 s at 100 Hz with three stamped streams ~ 100)
dead_reckoning_after_s: 0.15  # dead_reckoning once the newest accepted pose is older than 80 ms latency + 2 frames
visible_timeout_s: 0.15       # target_visible needs an accepted pose this recent (80 ms latency + 2 frames)
process_noise:                # white noise on the model's inputs: what f_Psi leaves out. Tuned on the
                              # simulator's plant (tests/estimation): NEES/3 = 0.8, i.e. slightly cautious
  thrust_m_s2_per_rt_hz: 0.1          # motor lag and thrust-model error along z_B
  body_rate_rad_s_per_rt_hz: 0.01     # rate-loop tracking error left with the measured rates as inputs
  gimbal_rate_rad_s_per_rt_hz: 0.1    # the servo's 30 ms lag on theta_dot commands
  ugv_accel_m_s2_per_rt_hz: 0.075     # UGV a_x message noise (0.1 m/s^2 at 50 Hz) and drag not in the bias
  ugv_yaw_rate_rad_s_per_rt_hz: 0.02  # omega_z message noise and the yaw-rate lag of the messages
  accel_bias_m_s3_per_rt_hz: 0.1      # drag changes with the airspeed: the bias follows within ~1 s
tag:                          # BundlePose: R_C_N, p_N_in_C with its 6x6 covariance in C
  gate_chi2: 27.86            # chi-square 6 dof, p = 0.9999: one false rejection per ~3 min at 30 Hz
  cov_scale: 1.0              # trust the PnP covariance as given
  min_position_sigma_m: 0.005 # floor against an over-confident PnP (per axis, added)
  min_attitude_sigma_deg: 0.2 # floor (per axis, added)
  uv_fallback: true           # a gated pose's bundle-centre (u_I, v_I) may still be fused (bearing only)
  uv_sigma_px: 2.0            # of that bearing: ~1 px corner noise, centre of a PnP
  uv_gate_chi2: 18.42         # chi-square 2 dof, p = 0.9999
attitude:                     # the autopilot's attitude: roll and pitch relative to N while the UGV is level
  tilt_sigma_deg: 0.5         # autopilot tilt error plus a not perfectly level UGV
  gate_chi2: 21.11            # chi-square 3 dof, p = 0.9999 (the up vector has 2 dof: conservative)
  use_measured_rates: true    # predict with the measured body rates: the rate loop lags ~45 ms (README.md)
  rates_max_age_s: 0.03       # older rate measurements fall back to the command (3 autopilot periods)
  max_rate_rad_s: 20.0        # larger measured rates are invalid (a real multirotor stays below ~10)
gimbal:                       # angle feedback
  sigma_deg: 0.3              # servo encoder reading
  gate_chi2: 15.14            # chi-square 1 dof, p = 0.9999
init:                         # prior before the first pose (the pose's covariance then takes over)
  position_sigma_m: 1.0
  velocity_sigma_m_s: 2.0     # velocity unknown at start
  attitude_sigma_deg: 20.0
  gimbal_sigma_deg: 2.0
  accel_bias_sigma_m_s2: 0.3  # drag of ~0.5 N on 2 kg at 3-4 m/s airspeed
  gimbal_max_age_s: 0.1       # a gimbal reading this close to the first pose's capture initialises theta
divergence:                   # when the filter resets itself and re-initialises from the next pose
  max_position_sigma_m: 2.0   # ~3.5 s of dead reckoning: beyond it the estimate is of no use
  max_attitude_sigma_deg: 45.0
  max_consecutive_gated: 15   # 0.5 s of poses at 30 Hz all rejected: the filter, not the tags, is wrong
  max_consecutive_pose_gated: 45  # 1.5 s of poses gated though their bearings fit: a wrong but self-consistent state
  max_consecutive_gimbal_gated: 25  # 0.5 s of gimbal readings at 50 Hz: the state's angle, not the encoder, is wrong
  max_predict_gap_s: 1.0      # the control loop stalled: start over
