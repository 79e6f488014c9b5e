# Performance Boundary Under Scaled Task Complexity: the UGV motion is fixed (scripted) and the
# relative figure-8 varies. This file is the Standard / Medium cell; the experiment makes the six
# cells with sim.scenario.figure8_variant(base, shape, scale) (standard|eccentric x small|medium|large).
name: figure8
duration_s: 60.0
seed: 2
ugv_motion:
  kind: scripted
  commands:                          # moderate, turning, accelerating profile
    - {t_s: 0.0,  speed_m_s: 1.0, yaw_rate_rad_s: 0.0}
    - {t_s: 6.0,  speed_m_s: 2.0, yaw_rate_rad_s: 0.3}
    - {t_s: 14.0, speed_m_s: 3.0, yaw_rate_rad_s: 0.0}
    - {t_s: 22.0, speed_m_s: 2.5, yaw_rate_rad_s: -0.5}
    - {t_s: 30.0, speed_m_s: 4.0, yaw_rate_rad_s: 0.0}
    - {t_s: 38.0, speed_m_s: 2.0, yaw_rate_rad_s: 0.6}
    - {t_s: 46.0, speed_m_s: 3.0, yaw_rate_rad_s: -0.3}
    - {t_s: 54.0, speed_m_s: 1.0, yaw_rate_rad_s: 0.0}
reference:
  kind: figure8
  shape: standard
  scale: medium                      # A = 2 m (small 1 m, large 3 m)
  rate_rad_s: 0.5                    # one figure-8 every 12.6 s
  height_m: 2.0
initial:
  ugv_speed_m_s: 1.0
