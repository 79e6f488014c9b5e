"""One (method, scenario) trial as a picklable job, run in a worker process."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

SERIES_FOR_PLOTS = ("t", "p_B_in_N", "p_ref", "u_I", "v_I", "visible", "gimbal_angle", "cmd_omega", "omega_B", "ugv_v_x",
                    "ugv_a_x", "ugv_omega_z")
PATH_HZ = 10.0  # rate of the decimated relative path a row keeps (keep_path)


@dataclass(frozen=True)
class TrialJob:
    method: str
    scenario: dict  # sim.scenario.Scenario.model_dump()
    trial: int
    vehicle_path: str = "vehicle.yaml"
    sim_path: str = "sim.yaml"
    keep_uv: bool = True  # image coordinates of the visible frames, for the scatter plot
    keep_series: bool = False  # the time series needed by plots.trial_overview
    keep_path: bool = False  # the relative path in N at PATH_HZ (flown and reference x-y), for path figures
    tag: str = ""  # free label carried into the row (e.g. figure-8 cell)
    predictor: str = "zoh"  # target-motion predictor: 'zoh' | 'tcn'
    ugv_motion: str | None = None  # 'truth' | 'odometry' overrides the sim config's ugv_motion.source
    mpc: dict | None = None  # an MPCConfig dump (--weights, a tuning trial); None: configs/mpc/<method>.yaml
    perception: str = "truth"  # 'truth' (measurement model) | 'tags' (rendered frames, detector, estimator)


def check_configs(vehicle_path: str, sim_path: str, ugv_motion: str | None = None) -> None:
    """Load the configs a job names, here, before any trial runs (a bad file: ConfigError naming
    the field, not an error in every worker)."""
    from common.config import load_vehicle
    from sim.config import load_sim_config

    load_vehicle(vehicle_path)
    load_sim_config(sim_path, ugv_motion)


def load_base_scenario(path, duration_s: float | None = None):
    """The experiment's base scenario (``sim.scenario.Scenario``), with an optional duration
    override (s) validated like the file (``common.config.with_overrides``)."""
    from common.config import with_overrides
    from sim.scenario import load_scenario

    base = load_scenario(path)
    return base if duration_s is None else with_overrides(base, "--duration", duration_s=float(duration_s))


def controller_factory(method: str, vehicle, predictor: str = "zoh", model_path: str | None = None, cfg=None, **kwargs):
    """factory(reference) -> Controller for ``sim.closed_loop.run_trial``; ``model_path``: a TCN
    checkpoint other than the shipped one; ``cfg``: an MPCConfig instead of configs/mpc/<method>.yaml."""
    from uav_agent.control.controllers import make_controller

    from uav_agent.prediction.factory import PredictorChoice

    choice = PredictorChoice(kind=predictor, model=None if model_path is None else str(model_path))

    def factory(reference):
        return make_controller(method, reference, vehicle, predictor=choice.build(), cfg=cfg, **kwargs)

    return factory


def simulate(job, record: bool, model_path: str | None = None):
    """(vehicle, scenario, ``sim.closed_loop.TrialResult``) of a job's trial: the job's configs,
    its UGV-motion source, ``job.method`` with ``job.predictor`` and the job's MPC config
    (``job.mpc``, if it has one; a TrialJob or an AblationJob)."""
    from common.config import load_vehicle
    from sim.closed_loop import run_trial
    from sim.config import load_sim_config
    from sim.scenario import Scenario
    from uav_agent.control.config import MPCConfig

    vehicle = load_vehicle(job.vehicle_path)
    sim_cfg = load_sim_config(job.sim_path, job.ugv_motion)
    scenario = Scenario.model_validate(job.scenario)
    mpc = getattr(job, "mpc", None)
    cfg = None if mpc is None else MPCConfig.model_validate(mpc)
    factory = controller_factory(job.method, vehicle, job.predictor, model_path=model_path, cfg=cfg)
    return vehicle, scenario, run_trial(scenario, factory, vehicle, sim_cfg, record=record,
                                        perception=getattr(job, "perception", "truth"))


def decimated_path(series: dict, rate_hz: float = PATH_HZ) -> dict:
    """{'t': (M,), 'flown_N': (M, 2), 'ref_N': (M, 2)} float32: x-y of B in N, flown and reference,
    every 1 / rate_hz s of the trial's series (m, s)."""
    t = series["t"]
    step = max(1, int(round(1.0 / (rate_hz * (t[1] - t[0]))))) if t.size > 1 else 1
    sl = slice(0, None, step)
    return {"t": t[sl].astype(np.float32), "flown_N": series["p_B_in_N"][sl, :2].astype(np.float32),
            "ref_N": series["p_ref"][sl, :2].astype(np.float32)}


def envelope_fields(vehicle, series: dict) -> dict:
    """The row's ``env_*`` window counts (``experiments.envelope``) of a recorded trial."""
    from experiments.envelope import WINDOW_S, trial_envelope

    t = series["t"]
    period = float(t[1] - t[0]) if t.size > 1 else WINDOW_S  # under two samples: no window either way
    q = vehicle.quadrotor
    return trial_envelope(series, period, q.speed_max_m_s, q.accel_max_m_s2)


def estimate_rmse(series: dict) -> float:
    """RMS distance (m) between the relative position the controller was given (``x_meas``: the
    estimator's with tags, the measurement model's with truth) and the truth, over the trial."""
    if "x_meas" not in series or not len(series["x_meas"]):
        return float("nan")
    err = np.linalg.norm(series["x_meas"][:, :3] - series["p_B_in_N"], axis=1)
    err = err[np.isfinite(err)]
    return float(np.sqrt(np.mean(err ** 2))) if err.size else float("nan")


def run_job(job: TrialJob) -> dict:
    """Run the trial; return a flat row of metrics and envelope counts (+ 'uv' (N, 2) float32,
    + 'series', + 'path')."""
    vehicle, scenario, result = simulate(job, record=True)  # recording costs ~nothing; the envelope needs it
    m = result.metrics
    row = {
        "trial": job.trial,
        "method": job.method,
        "predictor": job.predictor,
        "tag": job.tag,
        "scenario": scenario.name,
        "seed": scenario.seed,
        **m.as_dict(),
        "controller_ms_p50": result.timing.get("controller_ms_p50", float("nan")),
        "controller_ms_p99": result.timing.get("controller_ms_p99", float("nan")),
        "plant_ms_mean": result.timing.get("plant_ms_mean", float("nan")),
        "wall_s": result.timing.get("wall_s", float("nan")),
        "status_counts": dict(result.status_counts),
        "error": result.error,
    }
    s = result.series
    row.update(envelope_fields(vehicle, s))
    row["estimate_rmse_m"] = estimate_rmse(s)
    if job.keep_uv and s:
        vis = s["visible"].astype(bool)
        row["uv"] = np.stack([s["u_I"][vis], s["v_I"][vis]], axis=1).astype(np.float32)
    if job.keep_series and s:
        row["series"] = {k: s[k] for k in SERIES_FOR_PLOTS if k in s}
    if job.keep_path and s:
        row["path"] = decimated_path(s)
    return row


def describe(job: TrialJob, row: dict) -> str:
    return f"{job.method} #{job.trial}: {row['outcome']} rmse {row['rmse_m']:.2f} m, vis {row['visibility_rate']:.2f}"
