"""The ablation's unit of work: one (predictor, trial) job and the row it returns."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from experiments.ablation.stats import PREDICTOR_PAIR, event_stats, motion_changes


@dataclass(frozen=True)
class AblationJob:
    """One (predictor, trial): a picklable job for the executor (``experiments.runner``)."""

    predictor: str
    scenario: dict  # sim.scenario.Scenario.model_dump()
    trial: int
    vehicle_path: str = "vehicle.yaml"
    sim_path: str = "sim.yaml"
    model_path: str | None = None
    error_window_s: float = 5.0
    rate_window_s: float = 2.0
    method: str = field(default="copa")
    ugv_motion: str | None = None  # 'truth' | 'odometry' overrides the sim config's ugv_motion.source
    mpc: dict | None = None  # COPA's MPCConfig dump (--weights); None: configs/mpc/copa.yaml


def run_ablation_job(job: AblationJob) -> dict:
    """Run the trial (``experiments.trial.simulate``: COPA with ``job.predictor``); return the
    trial's metrics row with its max error and its motion-change events."""
    from experiments.trial import envelope_fields, simulate

    vehicle, scenario, result = simulate(job, record=True, model_path=job.model_path)
    s = result.series
    err = np.linalg.norm(s["p_B_in_N"] - s["p_ref"], axis=1)
    u = vehicle.ugv
    changes = motion_changes(scenario.ugv_schedule(), u.speed_max_m_s, u.yaw_rate_max_rad_s)
    return {
        "trial": job.trial,
        "predictor": job.predictor,
        "method": job.method,
        "scenario": scenario.name,
        "seed": scenario.seed,
        **result.metrics.as_dict(),
        "max_error_m": float(np.nanmax(err)) if err.size else math.nan,
        "controller_ms_p50": result.timing.get("controller_ms_p50", math.nan),
        "wall_s": result.timing.get("wall_s", math.nan),
        "error": result.error,
        "events": event_stats(s, changes, job.error_window_s, job.rate_window_s),
        **envelope_fields(vehicle, s),
    }


def describe(job: AblationJob, row: dict) -> str:
    return f"{job.predictor} #{job.trial}: {row['outcome']} rmse {row['rmse_m']:.2f} m, max err {row['max_error_m']:.2f} m"


def job_key(job: AblationJob) -> str:
    return f"{job.predictor}/{job.trial:04d}"


def build_jobs(args) -> list[AblationJob]:
    """Trial j flown with each predictor on the same scenario (paired by construction)."""
    from experiments.cliopts import weights_by_method
    from experiments.trial import load_base_scenario
    from sim.scenario import random_trial_scenario

    base = load_base_scenario(args.scenario, args.duration)
    model = str(args.model) if getattr(args, "model", None) is not None else None
    mpc = weights_by_method(getattr(args, "weights", None), ["copa"]).get("copa")
    jobs = []
    for j in range(args.trials):
        sc = random_trial_scenario(base, j, args.seed).model_dump()
        for p in PREDICTOR_PAIR:
            jobs.append(AblationJob(p, sc, j, args.vehicle, args.sim_config, model, args.error_window, args.rate_window,
                                    ugv_motion=args.ugv_motion, mpc=mpc))
    return jobs
