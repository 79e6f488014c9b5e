"""The four conditions as scenarios, the trial job, and what a trial measures (pure functions of
its series).

Condition scenarios (``condition_scenario``): the base scenario (``scenarios/gimbal_conditions.yaml``)
with the UGV on a circle — one scripted command from t = 0, speed v (the base's first command, or
``--ugv-speed``) and yaw rate omega_ugv, so r_ugv = v / omega_ugv — and the UAV's reference a
counter-clockwise relative circle of r_rel at omega_rel (``experiments.paper.GIMBAL_CONDITIONS``).
Both turn the same way (omega > 0, counter-clockwise seen from above): the relative vector then
turns at omega_ugv + omega_rel in W, the harder of the two senses the paper leaves open.

Per trial (``condition_stats``):

- body pitch: the ZYX-Euler pitch of q_N_B (the same as of q_W_B: N and W differ by a yaw);
  positive = nose down in FLU. Peak |pitch|, the gimbal angle's min / max and the share of samples
  with |theta| within ``LIMIT_TOL_DEG`` of the servo's limit are taken after ``settle_s`` (the start
  from a level hover with the UGV not yet turning is not the condition's steady orbit), and over
  the whole run (``*_all``);
- vertical-FOV exits, over the whole run: frames with the target not visible, |v_I| > v_max and
  |u_I| <= u_max (out through the top or bottom edge only), their episodes (runs of consecutive
  frames) and total time; horizontal exits and all frames without the target beside them;
- visibility, RMSE, image distances: ``sim.metrics`` (whole run), and the envelope counts;
- what the condition asks of the UAV: ``required_accel_m_s2`` (perfect tracking's peak horizontal
  acceleration) and the tilt atan(a / g) it takes.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from experiments.paper import GIMBAL_CONDITIONS

LIMIT_TOL_DEG = 0.5  # |theta| this close to the servo limit counts as at the limit
FIGURE_HZ = 20.0  # rate of the series a row keeps for the figure


def condition_scenario(base, condition: str, ugv_speed_m_s: float | None = None):
    """The ``sim.scenario.Scenario`` of one condition ('a'..'d') from the base scenario (module
    docstring). ValueError if the base is not a scripted UGV motion with a circle reference."""
    from common.reference import CircleSpec
    from sim.scenario import ScriptedMotion

    if condition not in GIMBAL_CONDITIONS:
        raise ValueError(f"unknown condition {condition!r}; choose from {list(GIMBAL_CONDITIONS)}")
    if not isinstance(base.ugv_motion, ScriptedMotion) or not isinstance(base.reference, CircleSpec):
        raise ValueError(f"the gimbal-conditions base scenario {base.name!r} needs a scripted ugv_motion and a circle "
                         "reference")
    c = GIMBAL_CONDITIONS[condition]
    v = float(base.ugv_motion.commands[0].speed_m_s if ugv_speed_m_s is None else ugv_speed_m_s)
    motion = ScriptedMotion.model_validate({
        "kind": "scripted", "lateral_accel_limit_m_s2": base.ugv_motion.lateral_accel_limit_m_s2,
        "commands": [{"t_s": 0.0, "speed_m_s": v, "yaw_rate_rad_s": c["omega_ugv_rad_s"]}]})
    ref = CircleSpec.model_validate({**base.reference.model_dump(), "radius_m": c["r_rel_m"],
                                     "rate_rad_s": c["omega_rel_rad_s"]})
    initial = base.initial.model_copy(update={"ugv_speed_m_s": v})
    return base.model_copy(update={"name": f"{base.name}-{condition}", "ugv_motion": motion, "reference": ref,
                                   "initial": initial})


def ugv_circle(scenario) -> dict:
    """The UGV's commanded circle of a condition scenario: speed (m/s), yaw rate (rad/s), radius (m)."""
    cmd = scenario.ugv_motion.commands[0]
    w = cmd.yaw_rate_rad_s
    return {"speed_m_s": cmd.speed_m_s, "omega_rad_s": w, "radius_m": abs(cmd.speed_m_s / w) if w else math.inf}


def required_accel_m_s2(ugv_speed_m_s: float, omega_ugv_rad_s: float, omega_rel_rad_s: float, r_rel_m: float) -> float:
    """Peak horizontal acceleration (m/s^2, in W) of perfect tracking in the steady orbit: the UGV's
    centripetal v omega_ugv plus the relative vector's r_rel (omega_ugv + omega_rel)^2, which align
    once per relative turn. The tilt it takes at constant height is atan(a / g)."""
    return abs(r_rel_m) * (omega_ugv_rad_s + omega_rel_rad_s) ** 2 + abs(ugv_speed_m_s * omega_ugv_rad_s)


@dataclass(frozen=True)
class ConditionJob:
    """One (predictor, condition) trial of COPA: a picklable job for the executor."""

    condition: str
    predictor: str
    scenario: dict  # sim.scenario.Scenario.model_dump()
    vehicle_path: str = "vehicle.yaml"
    sim_path: str = "sim.yaml"
    model_path: str | None = None
    ugv_motion: str | None = None
    mpc: dict | None = None  # COPA's MPCConfig dump (--weights); None: configs/mpc/copa.yaml
    settle_s: float = 5.0
    method: str = "copa"


def pitch_rad(q_wxyz: np.ndarray) -> np.ndarray:
    """Body pitch (rad) of (K, 4) wxyz quaternions: ``sim.metrics.body_pitch_rad``."""
    from sim.metrics import body_pitch_rad

    return body_pitch_rad(q_wxyz)


def exit_episodes(mask: np.ndarray) -> int:
    """Runs of consecutive True in a (K,) boolean series."""
    m = np.asarray(mask, dtype=bool)
    return int(np.count_nonzero(m[1:] & ~m[:-1]) + (1 if m.size and m[0] else 0))


def fov_exits(u_I, v_I, visible, u_max_px: float, v_max_px: float, period_s: float) -> dict:
    """Vertical / horizontal FOV exits of the truth image coordinates (module docstring)."""
    u, v, vis = (np.asarray(a) for a in (u_I, v_I, visible))
    vis = vis.astype(bool)
    vert = ~vis & (np.abs(v) > v_max_px) & (np.abs(u) <= u_max_px)
    horiz = ~vis & (np.abs(u) > u_max_px)
    return {"vfov_exit_frames": int(vert.sum()), "vfov_exit_episodes": exit_episodes(vert),
            "vfov_exit_time_s": float(vert.sum() * period_s), "hfov_exit_frames": int(horiz.sum()),
            "invisible_frames": int((~vis).sum())}


def _deg_max(a) -> float:
    return float(np.degrees(np.max(a))) if np.size(a) else math.nan


def _deg_min(a) -> float:
    return float(np.degrees(np.min(a))) if np.size(a) else math.nan


def condition_stats(series: dict, settle_s: float, gimbal_limit_rad: float, u_max_px: float, v_max_px: float) -> dict:
    """Pitch, gimbal range and FOV exits of a trial's series (module docstring)."""
    t = series["t"]
    period = float(t[1] - t[0]) if t.size > 1 else math.nan
    pitch = pitch_rad(series["q_N_B"])
    theta = np.asarray(series["gimbal_angle"], dtype=float)
    late = t >= settle_s
    at_limit = np.abs(theta[late]) >= gimbal_limit_rad - math.radians(LIMIT_TOL_DEG)
    out = {
        "settle_s": settle_s,
        "settled_samples": int(late.sum()),
        "peak_pitch_deg": _deg_max(np.abs(pitch[late])),
        "pitch_min_deg": _deg_min(pitch[late]),
        "pitch_max_deg": _deg_max(pitch[late]),
        "peak_pitch_all_deg": _deg_max(np.abs(pitch)),
        "gimbal_min_deg": _deg_min(theta[late]),
        "gimbal_max_deg": _deg_max(theta[late]),
        "gimbal_min_all_deg": _deg_min(theta),
        "gimbal_max_all_deg": _deg_max(theta),
        "gimbal_limit_deg": math.degrees(gimbal_limit_rad),
        "gimbal_at_limit_fraction": float(at_limit.mean()) if at_limit.size else math.nan,
        "gimbal_reaches_limit": bool(at_limit.any()),
    }
    out.update(fov_exits(series["u_I"], series["v_I"], series["visible"], u_max_px, v_max_px, period))
    return out


def figure_series(series: dict, rate_hz: float = FIGURE_HZ) -> dict:
    """The decimated series the figure draws (float32): t, pitch, gimbal angle (rad), u_I, v_I (px),
    x-y of B in N flown and reference (m)."""
    t = series["t"]
    step = max(1, int(round(1.0 / (rate_hz * (t[1] - t[0]))))) if t.size > 1 else 1
    sl = slice(0, None, step)
    f32 = lambda a: np.asarray(a, dtype=np.float32)  # noqa: E731
    return {"t": f32(t[sl]), "pitch": f32(pitch_rad(series["q_N_B"])[sl]), "gimbal_angle": f32(series["gimbal_angle"][sl]),
            "u_I": f32(series["u_I"][sl]), "v_I": f32(series["v_I"][sl]), "flown_N": f32(series["p_B_in_N"][sl, :2]),
            "ref_N": f32(series["p_ref"][sl, :2])}


def run_condition_job(job: ConditionJob) -> dict:
    """Fly the condition with COPA and ``job.predictor``; the row: metrics, ``condition_stats``,
    envelope counts, the UGV circle and reference, and the decimated ``series`` for the figure."""
    from common.config import GRAVITY_M_S2
    from experiments.trial import envelope_fields, simulate
    from sim.scenario import Scenario

    vehicle, scenario, result = simulate(job, record=True, model_path=job.model_path)
    s = result.series
    cam, gim = vehicle.camera, vehicle.gimbal
    limit = min(abs(gim.angle_min_rad), abs(gim.angle_max_rad))
    ugv = ugv_circle(Scenario.model_validate(job.scenario))
    return {
        "condition": job.condition,
        "predictor": job.predictor,
        "method": job.method,
        "scenario": scenario.name,
        "seed": scenario.seed,
        "ugv_speed_m_s": ugv["speed_m_s"], "omega_ugv_rad_s": ugv["omega_rad_s"], "r_ugv_m": ugv["radius_m"],
        "omega_rel_rad_s": scenario.reference.rate_rad_s, "r_rel_m": scenario.reference.radius_m,
        "height_m": scenario.reference.height_m,
        "required_accel_m_s2": (a_req := required_accel_m_s2(ugv["speed_m_s"], ugv["omega_rad_s"],
                                                             scenario.reference.rate_rad_s, scenario.reference.radius_m)),
        "required_tilt_deg": math.degrees(math.atan2(a_req, GRAVITY_M_S2)),
        **result.metrics.as_dict(),
        **condition_stats(s, job.settle_s, limit, cam.u_max_px, cam.v_max_px),
        **envelope_fields(vehicle, s),
        "controller_ms_p50": result.timing.get("controller_ms_p50", math.nan),
        "wall_s": result.timing.get("wall_s", math.nan),
        "error": result.error,
        "series": figure_series(s),
    }


def describe(job: ConditionJob, row: dict) -> str:
    return (f"{job.predictor} ({job.condition}): {row['outcome']}, peak pitch {row['peak_pitch_deg']:.1f} deg, gimbal "
            f"{row['gimbal_min_deg']:.0f}..{row['gimbal_max_deg']:.0f} deg, vFOV exits {row['vfov_exit_frames']}")


def job_key(job: ConditionJob) -> str:
    return f"{job.predictor}/{job.condition}"
