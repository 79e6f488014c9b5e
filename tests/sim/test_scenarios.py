import math

import numpy as np
import pytest

from common.camera import Camera
from common.config import ConfigError, parse_config
from common.model import ModelParams
from common.reference import CircleReference, Figure8Reference
from sim.scenario import (
    Scenario,
    figure8_variant,
    initial_state,
    load_scenario,
    random_trial_scenario,
    ugv_command_at,
)
from sim.sensors import relative_truth
from sim.ugv import UGVState

BASE = {
    "name": "t",
    "duration_s": 30.0,
    "seed": 4,
    "ugv_motion": {"kind": "random"},
    "reference": {"kind": "circle"},
}


@pytest.mark.parametrize("name", ["random", "circle_demo", "figure8"])
def test_shipped_scenarios_load(name):
    s = load_scenario(f"scenarios/{name}.yaml")
    assert s.name == name
    assert s.ugv_schedule()[0][0] == 0.0


def test_random_yaml_is_the_papers_setting():
    s = load_scenario("scenarios/random.yaml")
    assert s.duration_s == 120.0 and s.ugv_motion.command_period_s == 10.0
    assert s.ugv_motion.speed_range_m_s == (0.0, 10.0) and s.ugv_motion.yaw_rate_range_rad_s == (-1.0, 1.0)
    assert isinstance(s.build_reference(), CircleReference)


@pytest.mark.parametrize(
    "patch, field",
    [
        ({"duration_s": -1}, "duration_s"),
        ({"ugv_motion": {"kind": "random", "speed_range_m_s": [5, 1]}}, "ugv_motion.random"),
        ({"ugv_motion": {"kind": "teleport"}}, "ugv_motion"),
        ({"ugv_motion": {"kind": "scripted", "commands": [{"t_s": 1.0, "speed_m_s": 1, "yaw_rate_rad_s": 0}]}}, "ugv_motion.scripted"),
        ({"ugv_motion": {"kind": "scripted", "commands": [{"t_s": 0.0, "speed": 1, "yaw_rate_rad_s": 0}]}}, r"ugv_motion\.scripted\.commands\.0\.speed"),
        ({"reference": {"kind": "circle", "radius": 2}}, r"reference\.circle\.radius"),
        ({"reference": {"kind": "figure8", "scale": "huge"}}, r"reference\.figure8\.scale"),
        ({"reference": {"kind": "figure8"}}, r"reference\.figure8"),
        ({"initial": {"perturbation": {"position_sigma_m": -1}}}, r"initial\.perturbation\.position_sigma_m"),
        ({"seeed": 3}, "seeed"),
    ],
)
def test_validation_errors_name_the_field(patch, field):
    with pytest.raises(ConfigError, match=field):
        parse_config({**BASE, **patch}, Scenario)


def test_random_schedule_is_reproducible_within_ranges_and_reaches_the_envelope():
    s = parse_config({**BASE, "duration_s": 1000.0}, Scenario)
    a, b = s.ugv_schedule(), s.ugv_schedule()
    assert a == b and len(a) == 100
    t, v, w = np.array(a).T
    assert np.allclose(np.diff(t), 10.0)
    assert v.min() >= 0 and v.max() <= 10 and v.max() > 9
    assert w.min() >= -1 and w.max() <= 1 and w.max() > 0.9 and w.min() < -0.9
    assert ugv_command_at(a, 15.0) == (v[1], w[1])


def test_random_trial_scenarios_are_shared_and_distinct():
    base = parse_config(BASE, Scenario)
    s3a, s3b, s4 = random_trial_scenario(base, 3, 11), random_trial_scenario(base, 3, 11), random_trial_scenario(base, 4, 11)
    assert s3a == s3b and s3a.ugv_schedule() == s3b.ugv_schedule()
    assert s3a.ugv_schedule() != s4.ugv_schedule()
    assert random_trial_scenario(base, 3, 12).ugv_schedule() != s3a.ugv_schedule()


def test_figure8_variants():
    base = load_scenario("scenarios/figure8.yaml")
    cells = {(sh, sc): figure8_variant(base, sh, sc) for sh in ("standard", "eccentric") for sc in ("small", "medium", "large")}
    for (sh, sc), s in cells.items():
        ref = s.build_reference()
        assert isinstance(ref, Figure8Reference) and ref.eccentric == (sh == "eccentric")
        assert ref.amplitude_m == {"small": 1.0, "medium": 2.0, "large": 3.0}[sc]
        assert s.ugv_schedule() == base.ugv_schedule()
    with pytest.raises(ValueError):
        figure8_variant(parse_config(BASE, Scenario), "standard", "small")


def test_initial_state_on_reference_with_gimbal_on_target(vehicle):
    s = parse_config({**BASE, "initial": {"ugv_speed_m_s": 3.0, "ugv_yaw_deg": 30.0, "ugv_position_m": [2.0, 1.0]}}, Scenario)
    ini = initial_state(s, vehicle)
    yaw = math.radians(30.0)
    ugv = UGVState(0.0, np.array([2.0, 1.0, 0.0]), yaw, 3.0, 0.0, 0.0)
    params = ModelParams.from_config(vehicle.camera, vehicle.gimbal)
    tr = relative_truth(ini.p_B_in_W, ini.v_B_in_W, ini.q_W_B, ugv, ini.gimbal_angle_rad, params, Camera.from_config(vehicle.camera))
    p_ref, v_ref = (a[0] for a in s.build_reference().sample(np.array([0.0])))
    assert np.allclose(tr.x[:3], p_ref) and np.allclose(tr.x[3:6], v_ref)
    assert tr.visible and abs(tr.x[10]) < 1e-6 and abs(tr.x[11]) < 1e-6  # on the optical axis
    # perturbation comes from the seed and is reproducible
    sp = parse_config({**BASE, "initial": {"perturbation": {"position_sigma_m": 0.2}}}, Scenario)
    a, b = initial_state(sp, vehicle), initial_state(sp, vehicle)
    unperturbed = initial_state(parse_config(BASE, Scenario), vehicle)
    assert np.allclose(a.p_B_in_W, b.p_B_in_W)
    assert 0.0 < np.linalg.norm(a.p_B_in_W - unperturbed.p_B_in_W) < 1.5


def test_grip_option_defaults_on_and_the_no_grip_file_flies_the_same_trials():
    on = load_scenario("scenarios/random.yaml")
    off = load_scenario("scenarios/random_no_grip.yaml")
    assert on.ugv_motion.lateral_accel_limit_m_s2 == 3.0 and off.ugv_motion.lateral_accel_limit_m_s2 is None
    assert parse_config(BASE, Scenario).ugv_motion.lateral_accel_limit_m_s2 == 3.0
    for j in (0, 7):
        assert random_trial_scenario(on, j, 0).ugv_schedule() == random_trial_scenario(off, j, 0).ugv_schedule()
    with pytest.raises(ConfigError, match=r"ugv_motion\.random\.lateral_accel_limit_m_s2"):
        parse_config({**BASE, "ugv_motion": {"kind": "random", "lateral_accel_limit_m_s2": 0.0}}, Scenario)
