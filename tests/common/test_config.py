import pytest

from common.config import ConfigError, VehicleConfig, load_vehicle, parse_config


def test_vehicle_yaml_loads_with_paper_camera():
    v = load_vehicle()
    assert v.camera.width_px == 640 and v.camera.height_px == 480
    # f_x from the horizontal FOV: 320 / tan(53 deg)
    assert v.camera.fx_px == pytest.approx(241.14, abs=0.01)
    assert v.camera.fy_px == pytest.approx(227.75, abs=0.01)
    assert v.quadrotor.thrust_max_m_s2 == pytest.approx(2.5 * 9.81)


def test_unknown_field_is_named():
    with pytest.raises(ConfigError, match=r"camera\.widht_px"):
        parse_config({"camera": {"widht_px": 10}}, VehicleConfig)


def test_out_of_range_field_is_named():
    with pytest.raises(ConfigError, match=r"camera\.hfov_deg"):
        parse_config({"camera": {"hfov_deg": 200}}, VehicleConfig)


def test_gimbal_range_checked():
    with pytest.raises(ConfigError, match="gimbal"):
        parse_config({"gimbal": {"angle_min_deg": 10, "angle_max_deg": -10}}, VehicleConfig)


def test_missing_file_is_clear(tmp_path):
    with pytest.raises(ConfigError, match="not found"):
        load_vehicle(tmp_path / "nope.yaml")
