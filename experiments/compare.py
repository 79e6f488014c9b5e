"""``copa experiment compare``: the four methods on shared randomized trials (paper, Sec. V-A1)."""

from __future__ import annotations

import time
from pathlib import Path

from common.config import load_vehicle
from experiments import plots
from experiments.cliopts import weights_by_method
from experiments.paper import COMPARE, COMPARE_NOTES, METHOD_LABELS
from experiments.runner import TrialRun, experiment_command, workers_of
from experiments.envelope import envelope_summary, report_lines
from experiments.summary import fmt, method_summary, provenance, provenance_line, write_json, write_rows_csv
from experiments.trial import TrialJob, check_configs, describe, load_base_scenario, run_job

OUTPUTS = ("summary.json", "trials.csv", "image_scatter.png", "rmse_distribution.png", "outcomes.png", "report.md")


def build_jobs(args) -> list[TrialJob]:
    """Trial j of every method shares scenario j (``random_trial_scenario(base, j, seed)``)."""
    from sim.scenario import random_trial_scenario

    base = load_base_scenario(args.scenario, args.duration)
    weights = weights_by_method(getattr(args, "weights", None), list(args.methods))
    jobs = []
    for j in range(args.trials):
        sc = random_trial_scenario(base, j, args.seed).model_dump()
        for m in args.methods:
            jobs.append(TrialJob(m, sc, j, args.vehicle, args.sim_config, predictor=args.predictor,
                                 ugv_motion=args.ugv_motion, mpc=weights.get(m), perception=args.perception))
    return jobs


def job_key(job: TrialJob) -> str:
    return f"{job.method}/{job.trial:04d}"


def options(args) -> dict:
    """What decides compare's results (run.json; --resume names the ones that changed)."""
    return {"trials": args.trials, "seed": args.seed, "methods": list(args.methods), "scenario": args.scenario,
            "duration": args.duration, "vehicle": args.vehicle, "sim_config": args.sim_config,
            "predictor": args.predictor, "ugv_motion": args.ugv_motion, "perception": args.perception,
            "weights": {w.method: str(w.path) for w in (getattr(args, "weights", None) or [])}}


@experiment_command("compare")
def run_compare(args) -> int:
    methods = list(args.methods)
    out: Path = args.out
    check_configs(args.vehicle, args.sim_config, args.ugv_motion)
    jobs = build_jobs(args)
    t0 = time.perf_counter()
    with TrialRun(args, "compare", options(args), OUTPUTS) as run:
        rows = run.run(run_job, jobs, [job_key(j) for j in jobs],
                       f"compare ({args.trials} trials x {len(methods)} methods)", describe)
        wall = time.perf_counter() - t0
        vehicle = load_vehicle(args.vehicle)
        q = vehicle.quadrotor
        summary = {"methods": {m: method_summary([r for r in rows if r["method"] == m]) for m in methods}}
        summary["envelope"] = envelope_summary(rows, lambda r: r["method"], methods, q.speed_max_m_s, q.accel_max_m_s2)
        pairs = plots.failed_pairs(rows, methods) if "copa" in methods else []
        summary["baseline_failed_copa_succeeded"] = {m: [j for b, j in pairs if b == m] for m in methods if m != "copa"}
        summary["config"] = {"trials": args.trials, "seed": args.seed, "scenario": str(args.scenario),
                             "workers": workers_of(args), "scheduler": args.scheduler,
                             "wall_s": wall, "predictor": args.predictor, "perception": args.perception,
                             "ugv_motion": args.ugv_motion or "configs/sim.yaml",
                             "weights": options(args)["weights"] or "configs/mpc",
                             "trial_wall_s_sum": float(sum(r.get("wall_s") or 0.0 for r in rows)),
                             "ugv_lateral_accel_limit_m_s2": _grip(jobs)}
        summary["provenance"] = provenance(args)
        write_json(out / "summary.json", summary)
        write_rows_csv(out / "trials.csv", rows)
        cam = vehicle.camera
        plots.image_scatter({m: _uv(rows, m) for m in methods}, cam.u_max_px, cam.v_max_px, out / "image_scatter.png")
        plots.rmse_distribution(rows, methods, out / "rmse_distribution.png")
        plots.outcome_bars(summary["methods"], methods, out / "outcomes.png")
        (out / "report.md").write_text(report(summary, methods, args))
    print((out / "report.md").read_text())
    print(f"wrote {out}/summary.json, trials.csv, trials.jsonl, image_scatter.png, rmse_distribution.png, "
          "outcomes.png, report.md")
    return 0


def _grip(jobs) -> float | str | None:
    """The UGV grip limit of the trials (m/s^2; None: off; 'mixed' if the jobs differ)."""
    limits = {j.scenario["ugv_motion"].get("lateral_accel_limit_m_s2") for j in jobs}
    return limits.pop() if len(limits) == 1 else "mixed"


def _uv(rows, m):
    import numpy as np

    parts = [r["uv"] for r in rows if r["method"] == m and "uv" in r and len(r["uv"])]
    return np.concatenate(parts) if parts else np.zeros((0, 2))


def _perception_text(perception: str) -> str:
    if perception == "tags":
        return ("tags (rendered 30 Hz camera frames, the AprilTag-bundle detector and the relative-state "
                "estimator, as on the robot)")
    return "truth (the measurement model: the true relative state with noise and latency)"


def report(summary: dict, methods: list[str], args) -> str:
    cfg = summary["config"]
    lines = [
        "# Comparison under randomized UGV motion (circular relative tracking)",
        "",
        f"{cfg['trials']} shared trials (seed {cfg['seed']}, scenario `{cfg['scenario']}`), "
        f"wall time {cfg['wall_s']:.0f} s with {_where(cfg)} (the trials' own wall times add up to "
        f"{cfg.get('trial_wall_s_sum', float('nan')):.0f} s). "
        "Paper: Gazebo + PX4 SITL, 30 trials; here: RotorPy plant (see README).",
        "",
        f"Perception: {_perception_text(cfg.get('perception', 'truth'))}",
        "",
        f"UGV grip limit on |v_x omega_z|: {_grip_text(cfg.get('ugv_lateral_accel_limit_m_s2'))} "
        "(not in the paper; `configs/scenarios/README.md`).",
        "",
        "| method | successes | Out-of-FOV | Out-of-Range | failed (crash) | RMSE (m) | visibility | median px | mean px | "
        "state RMSE (m) | paper successes | paper median px |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for m in methods:
        s = summary["methods"][m]
        p = COMPARE.get(m, {})
        lines.append(
            f"| {METHOD_LABELS.get(m, m)} | {s['successes']}/{s['trials']} | {s['out_of_fov']} | {s['out_of_range']} | "
            f"{s['failed']} | "
            f"{fmt(s['rmse_mean_m'])} | {fmt(100 * s['visibility_rate'] if s['visibility_rate'] is not None else None, '.3f')} % | {fmt(s['median_image_distance_px'], '.0f')} | "
            f"{fmt(s['mean_image_distance_px'], '.0f')} | {fmt(s.get('estimate_rmse_m'), '.3f')} | "
            f"{p.get('successes', '---')}/30 | {fmt(p.get('median_image_distance_px'), '.0f')} |"
        )
    lines += [
        "",
        "RMSE excludes Out-of-Range trials (as the paper); image distances pool all visible frames;",
        "'state RMSE': the relative position the controller was given against the truth (the estimator's with tags);",
        "'failed' trials (the UAV crashed, a state went non-finite or the controller raised) are their own column.",
        *COMPARE_NOTES,
        _weights_line(cfg.get("weights")),
        "",
        _pairs_line(summary.get("baseline_failed_copa_succeeded") or {}),
        "",
        *(report_lines(summary["envelope"], METHOD_LABELS) if summary.get("envelope") else []),
        provenance_line(summary.get("provenance")),
        "",
        "Figures: `image_scatter.png`, `rmse_distribution.png` (raincloud; dotted lines join the trials a baseline "
        "failed and COPA succeeded, as the paper's), `outcomes.png`.",
        "",
    ]
    return "\n".join(lines)


def _grip_text(v) -> str:
    if v is None:
        return "off"
    return f"{v:g} m/s^2" if isinstance(v, (int, float)) else str(v)


def _pairs_line(pairs: dict) -> str:
    parts = [f"{METHOD_LABELS.get(m, m)} {len(js)} ({', '.join(map(str, js))})" if js else f"{METHOD_LABELS.get(m, m)} 0"
             for m, js in pairs.items()]
    return "Trials a baseline failed (Out-of-Range or crash) and COPA succeeded: " + ("; ".join(parts) or "none") + "."



def _where(cfg: dict) -> str:
    return f"the Dask cluster {cfg['scheduler']}" if cfg.get("scheduler") else f"{cfg['workers']} workers"


def _weights_line(weights) -> str:
    if not weights or weights == "configs/mpc":
        return "Weights: `configs/mpc/*.yaml` (hand-tuned; see the comments there)."
    given = ", ".join(f"{m}: `{p}`" for m, p in weights.items())
    return f"Weights: {given}; the other methods `configs/mpc/*.yaml`."
