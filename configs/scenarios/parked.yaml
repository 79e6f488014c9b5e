# The UGV parked (at rest the whole time), the paper's 1 m relative circle at 2 m: for tests of the
# flight sequence and PX4's offboard rules against `copa sim vehicle`, where the UGV's own motion
# would only add noise (tests/integration/test_uav_cli.py).
name: parked
duration_s: 300.0
seed: 3
ugv_motion:
  kind: scripted
  commands:
    - {t_s: 0.0, speed_m_s: 0.0, yaw_rate_rad_s: 0.0}
reference:
  kind: circle
  radius_m: 1.0
  rate_rad_s: 0.5
  height_m: 2.0
