"""``copa experiment figure8``: Standard/Eccentric Figure-8 x Small/Medium/Large x methods
(paper, Sec. V-A2 and its table). The UGV motion is fixed; the relative trajectory's scale varies."""

from __future__ import annotations

import time
from pathlib import Path

from experiments.cliopts import weights_by_method
from experiments.paper import FIGURE8, METHOD_LABELS
from experiments.runner import TrialRun, experiment_command
from experiments.summary import fmt, provenance, provenance_line, write_json
from experiments.trial import TrialJob, check_configs, describe, load_base_scenario, run_job

SHAPES = ("standard", "eccentric")
SCALES = ("small", "medium", "large")
OUTPUTS = ("summary.json", "report.md", "figure8_paths.png")


def build_jobs(args) -> list[TrialJob]:
    from sim.scenario import figure8_variant

    base = load_base_scenario(args.scenario, args.duration)
    weights = weights_by_method(getattr(args, "weights", None), list(args.methods))
    jobs = []
    i = 0
    for shape in SHAPES:
        for scale in SCALES:
            sc = figure8_variant(base, shape, scale).model_dump()
            for m in args.methods:
                jobs.append(TrialJob(m, sc, i, args.vehicle, args.sim_config, keep_uv=False, keep_path=True,
                                     tag=f"{shape}/{scale}", predictor=args.predictor, ugv_motion=args.ugv_motion,
                                     mpc=weights.get(m), perception=args.perception))
            i += 1
    return jobs


def job_key(job: TrialJob) -> str:
    return f"{job.method}/{job.tag}"


def options(args) -> dict:
    return {"methods": list(args.methods), "scenario": args.scenario, "duration": args.duration,
            "vehicle": args.vehicle, "sim_config": args.sim_config, "predictor": args.predictor,
            "ugv_motion": args.ugv_motion, "perception": args.perception, "weights": {w.method: str(w.path) for w in (getattr(args, "weights", None) or [])}}


def cell(row: dict) -> dict:
    shape, scale = row["tag"].split("/")
    oor = row["outcome"] in ("out_of_range", "failed")
    return {
        "shape": shape,
        "scale": scale,
        "method": row["method"],
        "out_of_range": oor,
        "outcome": row["outcome"],
        "rmse_m": None if oor else row["rmse_m"],
        "visibility_rate": None if oor else row["visibility_rate"],
        "mean_image_distance_px": None if oor else row["mean_image_distance_px"],
        "std_image_distance_px": None if oor else row["std_image_distance_px"],
    }


@experiment_command("figure8")
def run_figure8(args) -> int:
    out: Path = args.out
    check_configs(args.vehicle, args.sim_config, args.ugv_motion)
    jobs = build_jobs(args)
    t0 = time.perf_counter()
    with TrialRun(args, "figure8", options(args), OUTPUTS) as run:
        rows = run.run(run_job, jobs, [job_key(j) for j in jobs], f"figure-8 (6 cells x {len(args.methods)} methods)",
                       describe)
        from common.config import load_vehicle
        from experiments import plots
        from experiments.envelope import envelope_summary

        methods = list(args.methods)
        q = load_vehicle(args.vehicle).quadrotor
        summary = {"cells": [cell(r) for r in rows],
                   "envelope": envelope_summary(rows, lambda r: r["method"], methods, q.speed_max_m_s,
                                                q.accel_max_m_s2),
                   "config": {"scenario": str(args.scenario), "wall_s": time.perf_counter() - t0,
                              "weights": options(args)["weights"] or "configs/mpc"},
                   "provenance": provenance(args)}
        write_json(out / "summary.json", summary)
        plots.figure8_paths(rows, methods, SHAPES, SCALES, out / "figure8_paths.png")
        (out / "report.md").write_text(report(summary["cells"], methods, summary))
    print((out / "report.md").read_text())
    print(f"wrote {out}/summary.json, report.md, figure8_paths.png")
    return 0


def report(cells: list[dict], methods: list[str], summary: dict | None = None) -> str:
    by = {(c["shape"], c["scale"], c["method"]): c for c in cells}
    head = " | ".join(METHOD_LABELS.get(m, m) for m in methods)
    lines = [
        "# Figure-8 relative trajectories at three scales",
        "",
        "Each cell: ours (paper). '---' = Out-of-Range, as the paper.",
        "",
    ]
    for title, key, spec, pidx in (
        ("Tracking RMSE (m)", "rmse_m", ".2f", 0),
        ("Visibility rate (%)", "visibility_rate", ".1f", 1),
        ("Mean image distance (px) ± std", "mean_image_distance_px", ".1f", 2),
    ):
        lines += [f"## {title}", "", f"| shape | scale | {head} |", "|---|---|" + "---|" * len(methods)]
        for shape in SHAPES:
            for scale in SCALES:
                vals = []
                for m in methods:
                    c = by.get((shape, scale, m))
                    paper = FIGURE8.get((shape, scale), {}).get(m, "missing")
                    ours = "n/a" if c is None else _cell_text(c, key, spec)
                    theirs = "---" if paper is None else ("n/a" if paper == "missing" else _paper_text(paper, pidx, spec))
                    vals.append(f"{ours} ({theirs})")
                lines.append(f"| {shape} | {scale} | " + " | ".join(vals) + " |")
        lines.append("")
    if summary is not None:
        from experiments.envelope import report_lines

        if summary.get("envelope"):
            lines += report_lines(summary["envelope"], METHOD_LABELS)
        lines += [provenance_line(summary.get("provenance")), ""]
    lines += ["Figure: `figure8_paths.png` (the paper's Fig. 8-shape: reference and flown relative paths per cell).", ""]
    return "\n".join(lines)


def _cell_text(c: dict, key: str, spec: str) -> str:
    if c["out_of_range"]:
        return "---"
    v = c[key]
    if key == "visibility_rate":
        v = None if v is None else 100.0 * v
    text = fmt(v, spec)
    if key == "mean_image_distance_px":
        text += f"±{fmt(c['std_image_distance_px'], '.1f')}"
    return text


def _paper_text(p: tuple, idx: int, spec: str) -> str:
    text = format(p[idx], spec)
    if idx == 2:
        text += f"±{p[3]:.1f}"
    return text
