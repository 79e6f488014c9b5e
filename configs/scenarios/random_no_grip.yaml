# The randomized comparison (random.yaml) without the UGV's grip limit: the plant no longer cuts
# the yaw rate at speed, so a 10 m/s, 1 rad/s command turns at 1 rad/s (10 m/s^2 lateral
# acceleration). The paper states only |a| <= 3 m/s^2 (longitudinal) and |omega| <= 1 rad/s.
# Same seeds and commands as random.yaml: `copa experiment compare --scenario
# scenarios/random_no_grip.yaml` flies the same trials as the default compare, grip off.
name: random_no_grip
duration_s: 120.0
seed: 0
ugv_motion:
  kind: random
  command_period_s: 10.0
  speed_range_m_s: [0.0, 10.0]
  yaw_rate_range_rad_s: [-1.0, 1.0]
  lateral_accel_limit_m_s2: null    # no grip limit (random.yaml: 3.0, the default)
reference:
  kind: circle
  radius_m: 1.0
  rate_rad_s: 0.5
  height_m: 2.0
initial:
  ugv_speed_m_s: 0.0
  perturbation:
    position_sigma_m: 0.1
    velocity_sigma_m_s: 0.1
    yaw_sigma_deg: 5.0
    gimbal_sigma_deg: 2.0
