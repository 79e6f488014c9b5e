# The paper's randomized comparison (Performance Under Varied Target Dynamics): 120 s, new UGV
# speed and yaw-rate commands every 10 s drawn from the seed; UAV on a 1 m relative circle.
# Trials use sim.scenario.random_trial_scenario(base, j, seed) to derive trial j's seed.
name: random
duration_s: 120.0
seed: 0
ugv_motion:
  kind: random
  command_period_s: 10.0
  speed_range_m_s: [0.0, 10.0]      # reaches the UGV envelope (10 m/s)
  yaw_rate_range_rad_s: [-1.0, 1.0] # reaches +-1 rad/s (the plant then limits |v w| <= 3 m/s^2)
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
