"""configs/mavlink.yaml: both sections load; mistakes name the field."""

import pytest

from common.config import ConfigError
from sim.vehicle.config import load_vehicle_sim_config
from uav_agent.mavlink.config import load_link_config, parse_connection


def test_shipped_config_loads():
    link = load_link_config()
    assert link.spec.scheme == "udpin" and link.spec.port == 14540 and link.spec.is_loopback()
    assert link.gimbal.kind == "mavlink_v2"
    sim = load_vehicle_sim_config()
    assert sim.endpoint.send_to_port == 14540 and sim.params.COM_OBL_RC_ACT == 4


def test_mistakes_name_the_field(tmp_path):
    p = tmp_path / "m.yaml"
    p.write_text("link:\n  conection: udpin:127.0.0.1:14540\n")
    with pytest.raises(ConfigError, match="conection"):
        load_link_config(p)
    p.write_text("link:\n  link_timeout_s: .inf\n")
    with pytest.raises(ConfigError, match="link_timeout_s"):
        load_link_config(p)
    p.write_text("sim_vehicle:\n  params:\n    COM_OF_LOSS_T: .nan\n")
    with pytest.raises(ConfigError, match="COM_OF_LOSS_T"):
        load_vehicle_sim_config(p)
    p.write_text("lnk: {}\n")
    with pytest.raises(ConfigError, match="top-level"):
        load_link_config(p)
    p.write_text("link:\n  message_rates_hz: {NOT_A_MESSAGE: 5}\n")
    with pytest.raises(ConfigError, match="NOT_A_MESSAGE"):
        load_link_config(p)
    p.write_text("link:\n  message_rates_hz: {ATTITUDE: -1}\n")
    with pytest.raises(ConfigError, match="ATTITUDE: rate must be in"):
        load_link_config(p)
    p.write_text("link:\n  message_rates_hz: {ATTITUDE: 0, HIGHRES_IMU: 25}\n")
    assert load_link_config(p).message_rates_hz == {"ATTITUDE": 0.0, "HIGHRES_IMU": 25.0}  # 0: stop it


def test_serial_connection_strings():
    s = parse_connection("serial:/dev/ttyTHS1:921600")
    assert (s.scheme, s.device, s.baud, s.pymavlink_device()) == ("serial", "/dev/ttyTHS1", 921600, "/dev/ttyTHS1")
    s = parse_connection("/dev/ttyACM0")
    assert (s.device, s.baud) == ("/dev/ttyACM0", None)
    assert parse_connection("udp:127.0.0.1:14540").pymavlink_device() == "udpin:127.0.0.1:14540"
