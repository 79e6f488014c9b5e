"""The shipped tuned weights (configs/mpc/tuned/, exported by ``copa experiment tune``): one per
method, each a complete MPC config for the method its file is named after (same horizon, other
weights than the hand-tuned file), that a controller is built from. What they fly is measured by
docs/results/compare_tuned and figure8_tuned."""

import pytest

from common.config import load_vehicle
from common.reference import CircleReference
from uav_agent.control.config import METHOD_FILES, MPC_CONFIG_DIR, load_mpc_config
from uav_agent.control.controllers import make_controller

TUNED_DIR = MPC_CONFIG_DIR / "tuned"


@pytest.mark.parametrize("method", sorted(METHOD_FILES))
def test_each_method_has_its_tuned_config(method):
    path = TUNED_DIR / METHOD_FILES[method]
    cfg = load_mpc_config(path)
    hand = load_mpc_config(method)
    assert cfg.method == method
    assert cfg.horizon == hand.horizon and cfg.dt_s == hand.dt_s  # only the weights were tuned
    assert cfg.Q != hand.Q or cfg.R != hand.R  # and they differ from the hand-tuned ones
    assert "copa experiment tune" in path.read_text().splitlines()[0]  # the study it came from
    ctl = make_controller(method, CircleReference(radius_m=1.0, rate_rad_s=0.5, height_m=2.0), load_vehicle(), cfg=cfg)
    assert ctl is not None
