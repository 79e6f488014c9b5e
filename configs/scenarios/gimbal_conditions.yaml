# The real-world gimbal-compensation test (paper Fig. realworld_exp1), in simulation: the base of
# `copa experiment gimbal-conditions`, which sets per condition the UGV's yaw rate and the relative
# circle's radius and rate (experiments/paper.py GIMBAL_CONDITIONS). As written this file is
# condition (a). Not in the paper, chosen here: the UGV's speed 1 m/s (r_ugv = v / omega_ugv:
# 2 m at 0.5 rad/s, 1.25 m at 0.8 rad/s), the height 2 m (the comparison's), both circles
# counter-clockwise (the relative vector turns at omega_ugv + omega_rel in W).
name: gimbal_conditions
duration_s: 60.0
seed: 11
ugv_motion:
  kind: scripted
  commands:
    - {t_s: 0.0, speed_m_s: 1.0, yaw_rate_rad_s: 0.5}
reference:
  kind: circle
  radius_m: 1.0
  rate_rad_s: 0.5
  height_m: 2.0
initial:
  ugv_speed_m_s: 1.0
