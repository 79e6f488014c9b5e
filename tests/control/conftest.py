import pytest

from common.config import VehicleConfig
from common.model import ActivePerceptionModel, ModelParams
from uav_agent.control.config import load_mpc_config


@pytest.fixture(scope="session")
def vehicle():
    return VehicleConfig()


@pytest.fixture(scope="session")
def params(vehicle):
    return ModelParams.from_config(vehicle.camera, vehicle.gimbal)


@pytest.fixture(scope="session")
def model(params):
    return ActivePerceptionModel(params, 0.1)


@pytest.fixture(scope="session")
def copa_cfg():
    return load_mpc_config("copa")

