import pytest

from common.config import VehicleConfig
from common.model import ActivePerceptionModel, ModelParams
from uav_agent.control.config import MPCConfig, load_mpc_config

# Behaviour tests run the MPC without its wall-clock budget: on a loaded CI machine a descheduled
# step would otherwise hit OSQP's time limit and be answered by the fallback, which is right on a
# robot but makes a test of the controller's logic depend on the machine's load. The time limit
# has its own tests (test_mpc.py::test_time_limit_*).
UNTIMED_BUDGET_MS = 1000.0


def _untimed(cfg: MPCConfig) -> MPCConfig:
    return cfg.model_copy(update={"step_budget_ms": UNTIMED_BUDGET_MS})


@pytest.fixture(scope="session")
def untimed():
    """untimed(cfg) -> cfg with the step budget lifted (see above)."""
    return _untimed


@pytest.fixture(scope="session")
def load_untimed():
    """load_untimed(method) -> the method's shipped config with the step budget lifted."""
    return lambda method: _untimed(load_mpc_config(method))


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
    return _untimed(load_mpc_config("copa"))
