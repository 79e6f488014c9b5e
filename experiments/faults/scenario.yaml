# The fault matrix's flights (tests/integration/test_fault_matrix.py, `copa demo --scenario
# experiments/faults/scenario.yaml --fault ...`): a moderate scripted UGV (1-2 m/s, gentle turns
# both ways) so that what a run shows is the faults' effect, not the UGV outrunning the UAV on a
# loaded machine; the UAV on the demo's 1 m relative circle. Schema: configs/scenarios/README.md.
name: faults
duration_s: 150.0
seed: 3
ugv_motion:
  kind: scripted
  commands:
    - {t_s: 0.0,   speed_m_s: 1.0, yaw_rate_rad_s: 0.0}
    - {t_s: 12.0,  speed_m_s: 1.5, yaw_rate_rad_s: 0.2}
    - {t_s: 24.0,  speed_m_s: 1.0, yaw_rate_rad_s: -0.2}
    - {t_s: 36.0,  speed_m_s: 2.0, yaw_rate_rad_s: 0.0}
    - {t_s: 48.0,  speed_m_s: 1.0, yaw_rate_rad_s: 0.25}
    - {t_s: 60.0,  speed_m_s: 1.5, yaw_rate_rad_s: -0.25}
    - {t_s: 72.0,  speed_m_s: 1.0, yaw_rate_rad_s: 0.0}
    - {t_s: 84.0,  speed_m_s: 1.5, yaw_rate_rad_s: 0.2}
    - {t_s: 96.0,  speed_m_s: 1.0, yaw_rate_rad_s: -0.2}
    - {t_s: 108.0, speed_m_s: 2.0, yaw_rate_rad_s: 0.0}
    - {t_s: 120.0, speed_m_s: 1.0, yaw_rate_rad_s: 0.0}
reference:
  kind: circle
  radius_m: 1.0
  rate_rad_s: 0.5
  height_m: 2.0
initial:
  ugv_speed_m_s: 0.0
