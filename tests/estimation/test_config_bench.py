"""The configuration file and its validation; the benchmark ``copa bench`` calls."""

import math

import pytest

from common.config import ConfigError, parse_config
from uav_agent.estimation import EstimatorConfig, load_estimator_config
from uav_agent.estimation.bench import bench_estimator


def test_the_yaml_is_the_defaults():
    assert load_estimator_config() == EstimatorConfig()


@pytest.mark.parametrize("data,field", [
    ({"history_s": float("nan")}, "history_s"),
    ({"history_s": float("inf")}, "history_s"),
    ({"max_step_s": -0.01}, "max_step_s"),
    ({"tag": {"gate_chi2": 0.0}}, "tag.gate_chi2"),
    ({"process_noise": {"thrust_m_s2_per_rt_hz": float("nan")}}, "process_noise.thrust_m_s2_per_rt_hz"),
    ({"attitude": {"tilt_sigma_deg": 1e9}}, "attitude.tilt_sigma_deg"),
    ({"delayed_update": "magic"}, "delayed_update"),
    ({"divergence": {"max_consecutive_gated": 0}}, "divergence.max_consecutive_gated"),
    ({"tag": {"gate": 3.0}}, "tag.gate"),  # unknown field
])
def test_bad_values_are_rejected_naming_the_field(data, field):
    with pytest.raises(ConfigError, match=f"field '{field}'"):
        parse_config(data, EstimatorConfig, "estimator.yaml")


def test_merge_window_must_be_small_against_the_step():
    with pytest.raises(ConfigError, match="node_merge_s"):
        parse_config({"node_merge_s": 0.01, "max_step_s": 0.02}, EstimatorConfig)


def test_bench_reports_per_cycle_times():
    r = bench_estimator(60, pin=False)
    assert r["n"] == 60 and set(r) >= {"p50", "p99", "cycle_p50", "cycle_p99"}
    assert all(math.isfinite(r[k]) and r[k] > 0 for k in ("p50", "p99", "cycle_p50", "cycle_p99"))
    assert r["p50"] <= r["p99"] and r["status"] == "nominal" and r["position_error_m"] < 0.1
