# 60 s demo: 1 m relative circle while the UGV starts, accelerates, turns both ways, S-curves
# and stops (scripted).
name: circle_demo
duration_s: 60.0
seed: 1
ugv_motion:
  kind: scripted
  commands:
    - {t_s: 0.0,  speed_m_s: 0.0, yaw_rate_rad_s: 0.0}
    - {t_s: 3.0,  speed_m_s: 2.0, yaw_rate_rad_s: 0.0}
    - {t_s: 10.0, speed_m_s: 2.0, yaw_rate_rad_s: 0.5}
    - {t_s: 16.0, speed_m_s: 3.0, yaw_rate_rad_s: 0.0}
    - {t_s: 22.0, speed_m_s: 3.0, yaw_rate_rad_s: -0.6}
    - {t_s: 28.0, speed_m_s: 3.0, yaw_rate_rad_s: 0.6}
    - {t_s: 34.0, speed_m_s: 5.0, yaw_rate_rad_s: 0.0}
    - {t_s: 42.0, speed_m_s: 1.5, yaw_rate_rad_s: 1.0}
    - {t_s: 50.0, speed_m_s: 0.0, yaw_rate_rad_s: 0.0}
reference:
  kind: circle
  radius_m: 1.0
  rate_rad_s: 0.5
  height_m: 2.0
