"""Shared fixtures: a tiny network config and a short simulated log (kept small: the suite runs
on loaded CPUs in well under a minute)."""

import pytest

from uav_agent.prediction.config import PredictorConfig


@pytest.fixture(scope="session")
def tiny_cfg() -> PredictorConfig:
    cfg = PredictorConfig()
    return cfg.model_copy(
        update={
            "model": cfg.model.model_copy(update={"channels": [16, 16, 16, 16], "head_hidden": 16, "dropout": 0.0}),
            "train": cfg.train.model_copy(
                update={"batch_size": 64, "windows_per_epoch": 1024, "epochs": 3, "eval_batch_size": 512, "num_threads": 1}
            ),
        }
    )


@pytest.fixture(scope="session")
def sim_log_path(tmp_path_factory):
    from uav_agent.prediction.data import write_log
    from sim.ugv_log import simulate_log

    cols = simulate_log(minutes=2.0, seed=3)
    return write_log(tmp_path_factory.mktemp("logs") / "sim.csv", cols, formats={"left_ticks": "%d", "right_ticks": "%d"})
