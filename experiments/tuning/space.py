"""What each method's study tunes (the paper's lists), as log-uniform ranges around a base config.

| method   | parameters (Optuna names)                                                          |
|----------|-------------------------------------------------------------------------------------|
| coni     | Q: position_xy, position_z, velocity_xy, velocity_z, tilt; R: thrust, body_rate_xy, body_rate_z |
| coni-poi | coni's + Q: image_u, image_v                                                        |
| coni-pid | coni's + Q: yaw (its flight MPC faces the UGV) + pid: kp, ki, kd                    |
| copa     | coni's + Q: image_u, image_v, gimbal_angle (Q_theta); R: gimbal_rate (R_theta_dot)  |

"Q and R" are the diagonal weights of ``uav_agent.control.config.StateWeights`` /
``ControlWeights``; x and y are tied (one parameter sets both: the relative circle has no
preferred horizontal axis), so are the roll and pitch body-rate weights. CoNi, CoNi-POI and COPA
fly with a free yaw (yaw weight 0 in their configs), so their yaw weight is not tuned. The MPC's
soft-constraint weights, horizon and solver settings stay as in the base config.

Each parameter is searched log-uniformly over [v / 10, 10 v] (``DECADES`` = 1 each side) around
its value v in the base config (``configs/mpc/<method>.yaml``, the hand-tuned weights, or
``--weights FILE``); tied values are centred on their geometric mean. The base config itself is
the study's first trial, so the tuned weights are never worse than it on the study's scenarios.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

DECADES = 1.0


@dataclass(frozen=True)
class Param:
    name: str  # the Optuna parameter
    paths: tuple[tuple, ...]  # where it goes in MPCConfig.model_dump(): (field, subfield[, index])
    unit: str


def _p(name: str, unit: str, *paths: tuple) -> Param:
    return Param(name, tuple(paths), unit)


CONI = (
    _p("Q.position_xy", "1/m^2", ("Q", "position", 0), ("Q", "position", 1)),
    _p("Q.position_z", "1/m^2", ("Q", "position", 2)),
    _p("Q.velocity_xy", "s^2/m^2", ("Q", "velocity", 0), ("Q", "velocity", 1)),
    _p("Q.velocity_z", "s^2/m^2", ("Q", "velocity", 2)),
    _p("Q.tilt", "1 (quaternion q_x, q_y)", ("Q", "tilt")),
    _p("R.thrust", "s^4/m^2", ("R", "thrust")),
    _p("R.body_rate_xy", "s^2/rad^2", ("R", "body_rate", 0), ("R", "body_rate", 1)),
    _p("R.body_rate_z", "s^2/rad^2", ("R", "body_rate", 2)),
)
IMAGE = (
    _p("Q.image_u", "1/px^2", ("Q", "image", 0)),
    _p("Q.image_v", "1/px^2", ("Q", "image", 1)),
)
SPACES: dict[str, tuple[Param, ...]] = {
    "coni": CONI,
    "coni-poi": CONI + IMAGE,
    "coni-pid": CONI + (
        _p("Q.yaw", "1 (quaternion q_w, q_z)", ("Q", "yaw")),
        _p("pid.kp", "1/s", ("pid", "kp")),
        _p("pid.ki", "1/s^2", ("pid", "ki")),
        _p("pid.kd", "1", ("pid", "kd")),
    ),
    "copa": CONI + IMAGE + (
        _p("Q.gimbal_angle", "1/rad^2", ("Q", "gimbal_angle")),
        _p("R.gimbal_rate", "s^2/rad^2", ("R", "gimbal_rate")),
    ),
}


def _get(d: dict, path: tuple):
    for k in path:
        d = d[k]
    return d


def _set(d: dict, path: tuple, value: float) -> None:
    for k in path[:-1]:
        d = d[k]
    if isinstance(d, tuple):
        raise TypeError("tuples must be lists in the dump")
    d[path[-1]] = value


def params_of(method: str) -> tuple[Param, ...]:
    try:
        return SPACES[method]
    except KeyError:
        raise ValueError(f"no search space for method {method!r}; expected one of {sorted(SPACES)}") from None


def base_values(method: str, base_cfg) -> dict[str, float]:
    """{parameter: its value in ``base_cfg``} (geometric mean of tied values); ValueError if one is
    not positive (a log range needs a positive centre)."""
    dump = base_cfg.model_dump(mode="json")
    out = {}
    for p in params_of(method):
        vals = [float(_get(dump, path)) for path in p.paths]
        if min(vals) <= 0.0:
            raise ValueError(f"cannot tune {p.name} of {method}: its base value is {min(vals)} (must be > 0)")
        out[p.name] = vals[0] if len(set(vals)) == 1 else math.exp(sum(math.log(v) for v in vals) / len(vals))
    return out


def search_space(method: str, base_cfg, decades: float = DECADES) -> dict:
    """{parameter: optuna FloatDistribution(v / 10^decades, v * 10^decades, log=True)}."""
    from optuna.distributions import FloatDistribution

    f = 10.0 ** decades
    return {name: FloatDistribution(v / f, v * f, log=True) for name, v in base_values(method, base_cfg).items()}


def space_description(space: dict) -> dict:
    """JSON-able {parameter: [low, high]} (stored with the study, checked on --resume)."""
    return {k: [float(d.low), float(d.high)] for k, d in sorted(space.items())}


def apply(method: str, base_cfg, params: dict[str, float]):
    """``base_cfg`` with ``params`` set (validated: a new MPCConfig)."""
    from common.config import parse_config

    dump = base_cfg.model_dump(mode="json")
    for p in params_of(method):
        if p.name not in params:
            continue
        for path in p.paths:
            _set(dump, path, float(params[p.name]))
    return parse_config(dump, type(base_cfg), f"tuning parameters {sorted(params)}")


def units(method: str) -> dict[str, str]:
    return {p.name: p.unit for p in params_of(method)}
