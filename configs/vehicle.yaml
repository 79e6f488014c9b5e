# The robots of the paper. Units are in the field names; angles in degrees at this edge.
quadrotor:
  mass_kg: 2.0
  thrust_to_weight: 2.5
  body_rate_max_rad_s: 1.0     # simulation envelope of the paper
  speed_max_m_s: 12.0
  accel_max_m_s2: 3.0
camera:                        # MVSUA: 640x480, 106 deg x 93 deg
  width_px: 640
  height_px: 480
  hfov_deg: 106.0
  vfov_deg: 93.0
  z_min_m: 0.3
gimbal:                        # single-axis pitch servo
  angle_min_deg: -83.0
  angle_max_deg: 83.0
  rate_max_deg_s: 180.0
  p_C_in_B_m: [0.08, 0.0, -0.06]
ugv:
  wheel_radius_m: 0.1
  track_width_m: 0.5
  encoder_ticks_per_rev: 2048
  speed_max_m_s: 10.0
  accel_max_m_s2: 3.0
  yaw_rate_max_rad_s: 1.0
  speed_time_constant_s: 0.3
  yaw_rate_time_constant_s: 0.2
