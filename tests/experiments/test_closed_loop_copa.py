"""A short closed-loop COPA run on the real plant (RotorPy UAV, UGV, gimbal servo, noisy sensors)."""

import numpy as np
import pytest

from common.config import load_vehicle
from experiments.trial import controller_factory
from sim.closed_loop import run_trial
from sim.config import load_sim_config
from sim.scenario import load_scenario


@pytest.fixture(scope="module")
def copa_result():
    vehicle = load_vehicle()
    scenario = load_scenario("scenarios/circle_demo.yaml").model_copy(update={"duration_s": 8.0})
    return run_trial(scenario, controller_factory("copa", vehicle), vehicle, load_sim_config(), record=True)


def test_copa_tracks_the_circle_and_keeps_the_target_centred(copa_result):
    m = copa_result.metrics
    assert m.outcome.value == "success"
    assert m.visibility_rate == 1.0
    assert m.rmse_m < 0.3
    assert m.median_image_distance_px < 40.0
    # the UGV starts moving at t = 3 s; the UAV follows it in the world
    s = copa_result.series
    assert np.linalg.norm(s["p_N_in_W"][-1, :2] - s["p_N_in_W"][0, :2]) > 3.0
    assert np.max(s["horizontal_distance"]) < 1.6


def test_copa_uses_the_gimbal(copa_result):
    theta = copa_result.series["gimbal_angle"]
    assert np.ptp(theta) > np.radians(3.0)  # the gimbal moves to keep the target centred
    assert copa_result.status_counts.get("ok", 0) > 0.9 * copa_result.metrics.n_samples
