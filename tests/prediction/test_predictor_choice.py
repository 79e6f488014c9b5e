"""The agents' ``predictor:`` config section."""

import pytest

from common.config import ConfigError, parse_config
from uav_agent.prediction.factory import PredictorChoice
from uav_agent.prediction.tcn import TCNPredictor
from uav_agent.prediction.zoh import ZOHPredictor


def test_default_is_the_shipped_tcn_and_zoh_is_selectable():
    assert isinstance(parse_config({}, PredictorChoice).build(), TCNPredictor)
    assert isinstance(parse_config({"kind": "zoh"}, PredictorChoice).build(), ZOHPredictor)


def test_a_checkpoint_path_is_checked_at_start_up(tmp_path):
    shipped = "uav_agent/prediction/models/tcn_sim.pt"
    choice = parse_config({"kind": "tcn", "model": shipped}, PredictorChoice)
    assert choice.model_path.is_file() and isinstance(choice.build(), TCNPredictor)
    with pytest.raises(ConfigError, match="model"):
        parse_config({"kind": "tcn", "model": str(tmp_path / "missing.pt")}, PredictorChoice)
    with pytest.raises(ConfigError, match="only used with kind: tcn"):
        parse_config({"kind": "zoh", "model": shipped}, PredictorChoice)
    with pytest.raises(ConfigError, match="kind"):
        parse_config({"kind": "kalman"}, PredictorChoice)
