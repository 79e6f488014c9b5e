import pytest

from common.config import load_vehicle
from sim.config import load_sim_config


@pytest.fixture(scope="session")
def vehicle():
    return load_vehicle()


@pytest.fixture(scope="session")
def sim_cfg():
    return load_sim_config()
