import numpy as np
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


def hover_ref(H, p=(1.0, 0.0, 2.0)):
    x_ref = np.zeros((H + 1, 13))
    x_ref[:, 0:3] = p
    x_ref[:, 6] = 1.0
    return x_ref
