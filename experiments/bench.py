"""``copa bench --json``: MPC step time in the closed loop (one core), the same OCP with IPOPT,
the simulator's real-time factor with COPA in the loop, and the runtime's link latency."""

from __future__ import annotations

import json
import os
import sys
import time

from uav_agent.control.bench import pin_to_one_core, summarize_ms


class _TimingRecorder:
    """Wraps a Controller and keeps the MPC's own timing split of every step."""

    def __init__(self, inner):
        self.inner = inner
        self.name = inner.name
        self.total_ms: list[float] = []
        self.split_ms: dict[str, list[float]] = {}
        self.problems = []

    def reset(self, t_s: float) -> None:
        self.inner.reset(t_s)

    def step(self, obs):
        cmd = self.inner.step(obs)
        t = cmd.info.get("timing_ms", {})
        if t:
            self.total_ms.append(t["total"])
            for k, v in t.items():
                self.split_ms.setdefault(k, []).append(v)
        return cmd


def bench_closed_loop(steps: int, vehicle_path: str, sim_path: str) -> tuple[dict, list]:
    """COPA on the demo scenario for ``steps`` controller steps; returns (figures, MPC problems seen)."""
    from common.config import load_vehicle, with_overrides
    from sim.closed_loop import run_trial
    from sim.config import load_sim_config
    from sim.scenario import load_scenario
    from experiments.trial import controller_factory

    vehicle = load_vehicle(vehicle_path)
    sim_cfg = load_sim_config(sim_path)
    sc = load_scenario("scenarios/circle_demo.yaml")
    sc = with_overrides(sc, "--steps", duration_s=steps / sim_cfg.rates.controller_hz)
    holder = {}

    def factory(ref):
        holder["rec"] = _TimingRecorder(controller_factory("copa", vehicle, record=True)(ref))
        return holder["rec"]

    t0 = time.perf_counter()
    result = run_trial(sc, factory, vehicle, sim_cfg, record=False)
    wall = time.perf_counter() - t0
    rec = holder["rec"]
    figures = {
        "mpc_step_ms": summarize_ms(rec.total_ms),
        "mpc_split_ms": {k: summarize_ms(v) for k, v in rec.split_ms.items() if k != "total"},
        "sim_realtime_factor": result.metrics.duration_s / wall,
        "closed_loop_outcome": result.metrics.outcome.value,
        "closed_loop_status_counts": dict(result.status_counts),
    }
    return figures, getattr(rec.inner, "problems", [])


def run_bench(args) -> int:
    skip = set(args.skip) if isinstance(args.skip, (list, tuple, set)) else {s.strip() for s in str(args.skip).split(",") if s.strip()}
    cpu = pin_to_one_core()
    out: dict = {"machine": {"cpu_pinned": cpu, "cores_available": os.cpu_count(), "python": sys.version.split()[0]}}
    figures, problems = bench_closed_loop(args.steps, args.vehicle, args.sim_config)
    out.update(figures)
    if "ipopt" not in skip:
        from uav_agent.control.bench import bench_ipopt

        out["ipopt_step_ms"] = bench_ipopt(problems, n_steps=args.ipopt_steps, vehicle_path=args.vehicle)
        out["speedup_vs_ipopt_p50"] = out["ipopt_step_ms"]["p50"] / out["mpc_step_ms"]["p50"]
    if "predictor" not in skip:
        from uav_agent.prediction.tcn import bench_predictor

        out["predictor_ms"] = bench_predictor(n=2000)
    if "ugv_link" not in skip:
        try:
            from experiments.bench_ugv import bench_ugv_link
        except ModuleNotFoundError:
            out["ugv_link_ms"] = None
        else:
            out["ugv_link_ms"] = bench_ugv_link()
    if args.json:
        print(json.dumps(out, indent=2))
    else:
        for k, v in out.items():
            print(f"{k}: {v}")
    return 0
