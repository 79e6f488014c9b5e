"""``copa sim fly``: one in-process closed-loop simulation (the UAV pipeline hosted by
``sim.closed_loop``, simulated time as fast as it runs); prints a summary and writes plots.
``copa demo`` flies the same pipeline as three real processes (``experiments.demo``)."""

from __future__ import annotations

from pathlib import Path

from rich.console import Console
from rich.table import Table

from experiments import plots
from experiments.summary import write_json


def run_fly(args) -> int:
    from common.config import load_vehicle
    from sim.closed_loop import run_trial
    from sim.config import load_sim_config
    from experiments.trial import controller_factory, load_base_scenario

    console = Console()
    vehicle = load_vehicle(args.vehicle)
    sim_cfg = load_sim_config(args.sim_config, args.ugv_motion)
    scenario = load_base_scenario(args.scenario, args.duration)
    out: Path = args.out
    out.mkdir(parents=True, exist_ok=True)

    from experiments.progress import sim_progress

    from experiments.cliopts import weights_by_method
    from uav_agent.control.config import MPCConfig

    weights = weights_by_method(getattr(args, "weights", None), [args.method])
    cfg = MPCConfig.model_validate(weights[args.method]) if args.method in weights else None
    with sim_progress(f"{args.method} on {scenario.name}", scenario.duration_s) as on_step:
        result = run_trial(
            scenario, controller_factory(args.method, vehicle, args.predictor, cfg=cfg), vehicle, sim_cfg, record=True,
            progress=on_step, perception=args.perception,
        )
    m = result.metrics
    table = Table(title=f"{args.method} on '{scenario.name}' ({m.duration_s:.1f} s simulated, {args.perception} perception)")
    table.add_column("metric")
    table.add_column("value", justify="right")
    rows = [
        ("outcome", m.outcome.value),
        ("exit status", m.exit_status.value),
        ("tracking RMSE", f"{m.rmse_m:.3f} m"),
        ("visibility rate", f"{100 * m.visibility_rate:.1f} %"),
        ("image distance mean ± std", f"{m.mean_image_distance_px:.1f} ± {m.std_image_distance_px:.1f} px"),
        ("image distance median", f"{m.median_image_distance_px:.1f} px"),
        ("max UAV speed / accel", f"{m.max_speed_m_s:.1f} m/s / {m.max_accel_m_s2:.1f} m/s²"),
        ("controller step p50 / p99", f"{result.timing['controller_ms_p50']:.2f} / {result.timing['controller_ms_p99']:.2f} ms"),
        ("real-time factor", f"{m.duration_s / result.timing['wall_s']:.1f}x"),
        ("controller status", ", ".join(f"{k}: {v}" for k, v in sorted(result.status_counts.items()))),
    ]
    for k, v in rows:
        table.add_row(k, v)
    console.print(table)
    cam = vehicle.camera
    png = plots.trial_overview(result.series, cam.u_max_px, cam.v_max_px, out / "demo.png", title=f"{args.method}: {scenario.name}")
    write_json(out / "summary.json", {**m.as_dict(), "perception": args.perception, "timing": result.timing,
                                      "status_counts": result.status_counts, "counters": result.counters})
    console.print(f"wrote {png} and {out / 'summary.json'}")
    return 0 if m.outcome.value == "success" else 1
