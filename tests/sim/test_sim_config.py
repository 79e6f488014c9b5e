import pytest

from common.config import ConfigError, parse_config
from sim.config import SimConfig, load_sim_config


def test_sim_yaml_loads_and_matches_the_documented_defaults():
    cfg = load_sim_config()
    assert cfg == SimConfig()
    assert cfg.rates.controller_hz == 100.0 and cfg.rates.ugv_motion_hz == 50.0
    assert cfg.rates.physics_substeps == 1
    assert cfg.limits.out_of_range_m == 5.0


def test_errors_name_the_field():
    with pytest.raises(ConfigError, match=r"measurement\.position_sigma"):
        parse_config({"measurement": {"position_sigma": 0.1}}, SimConfig)
    with pytest.raises(ConfigError, match=r"quadrotor\.integrator\.kind"):
        parse_config({"quadrotor": {"integrator": {"kind": "euler"}}}, SimConfig)
    with pytest.raises(ConfigError, match=r"rates"):
        parse_config({"rates": {"physics_dt_s": 0.003}}, SimConfig)


def test_noiseless_zeroes_noise_and_latency():
    c = SimConfig().noiseless()
    assert c.measurement.position_sigma_m == 0.0 and c.measurement.pose_latency_s == 0.0
    assert c.ugv_motion.latency_s == 0.0 and c.ugv_motion.history_s == 1.0
    assert c.encoders.slip_sigma == 0.0
