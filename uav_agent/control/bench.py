"""Timing helpers for ``copa bench``: the RTI MPC step and the IPOPT reference on the same
sequence of MPC problems.

* ``summarize_ms(samples)`` -> {'p50', 'p99', 'mean', 'max', 'n'} in ms.
* ``MPCController(..., record=True)`` keeps each problem (``MPCProblem``: x0, x_ref, psi,
  elapsed, ugv_speed) it solved;
  ``time_mpc(problems, cfg, vehicle)`` replays them through a fresh MPCSolver and
  ``time_ipopt(problems, cfg, vehicle)`` through :class:`IpoptMPC` (both warm-started the way
  they would be in the loop), so both are timed on the same states.
* ``model_closed_loop(...)`` makes such a sequence without the simulator: the RK4 model itself
  as the plant and a UGV with smoothly varying commands (for tests and quick measurements; the
  lead's ``copa bench`` uses the rotorpy closed loop).
* ``bench_ipopt(problems, n_steps)`` is what ``copa bench`` calls with the rotorpy loop's record.
* ``pin_to_one_core()`` restricts the process to one CPU (the targets are per core).

``python -m uav_agent.control.bench --steps 2000 --ipopt-steps 200`` prints one JSON object.
"""

from __future__ import annotations

import argparse
import json
import os
from collections.abc import Sequence

import numpy as np

from common.config import VehicleConfig, load_vehicle
from common.interfaces import Observation, UGVMotion
from common.model import ActivePerceptionModel, consistent_image_state, target_motion_from_primitives
from common.reference import CircleReference, Reference
from uav_agent.control.config import MPCConfig, load_mpc_config
from uav_agent.control.controllers import MPCController, MPCProblem
from uav_agent.control.ipopt_reference import IpoptMPC
from uav_agent.control.mpc import MPCSolver

Problem = MPCProblem


def summarize_ms(samples: Sequence[float]) -> dict:
    a = np.asarray(samples, dtype=float)
    if a.size == 0:
        return {"p50": float("nan"), "p99": float("nan"), "mean": float("nan"), "max": float("nan"), "n": 0}
    return {"p50": float(np.percentile(a, 50)), "p99": float(np.percentile(a, 99)),
            "mean": float(a.mean()), "max": float(a.max()), "n": int(a.size)}


def pin_to_one_core() -> int | None:
    """Pin this process to one CPU (the last one it may use); returns it, or None if unsupported."""
    try:
        cpus = sorted(os.sched_getaffinity(0))
        os.sched_setaffinity(0, {cpus[-1]})
        return cpus[-1]
    except (AttributeError, OSError):
        return None


def model_closed_loop(method: str = "copa", n_steps: int = 2000, *, cfg: MPCConfig | None = None,
                      vehicle: VehicleConfig | None = None, reference: Reference | None = None,
                      control_dt_s: float = 0.01, seed: int = 0):
    """Run a controller against the RK4 model as plant with a moving UGV (ZOH-consistent
    primitives, v_x up to ~10 m/s, |omega_z| <= 0.4 rad/s). Returns (controller, log) where log
    has arrays 't', 'x' (n+1, 13), 'u' (n, 5), 'status', 'timing_ms' (list of dicts), 'iter'."""
    vehicle = vehicle or load_vehicle()
    cfg = cfg or load_mpc_config(method)
    reference = reference or CircleReference(radius_m=1.5, rate_rad_s=0.5, height_m=2.0)
    ctl = MPCController(cfg, vehicle, reference, record=True)
    plant = ActivePerceptionModel(ctl.solver.params, control_dt_s)
    rng = np.random.default_rng(seed)
    x = np.zeros(13)
    x[0:3] = [0.5, -1.0, 1.5] + rng.normal(0.0, 0.2, 3)
    x[6] = 1.0
    x = consistent_image_state(x, ctl.solver.params)
    xs, us, status, timing, iters = [x.copy()], [], [], [], []
    v_x = 0.0
    ph = rng.uniform(0, 2 * np.pi, 2)
    for i in range(n_steps):
        t = i * control_dt_s
        a_x = float(np.clip(1.0 * np.sin(0.2 * t + ph[0]), -3.0, 3.0)) if v_x < 10.0 else 0.0
        w_z = 0.4 * np.sin(0.13 * t + ph[1])
        obs = Observation(t, x.copy(), True, (UGVMotion(t, v_x, a_x, w_z),))
        cmd = ctl.step(obs)
        u = np.array([cmd.thrust_m_s2, *cmd.omega_B, cmd.gimbal_rate])
        x = np.asarray(plant.F(x, u, target_motion_from_primitives(v_x, a_x, w_z))).ravel()
        v_x += control_dt_s * a_x
        xs.append(x.copy()); us.append(u); status.append(cmd.status)
        timing.append(cmd.info["timing_ms"]); iters.append(cmd.info["osqp_iter"])
    log = {"t": np.arange(n_steps + 1) * control_dt_s, "x": np.array(xs), "u": np.array(us),
           "status": status, "timing_ms": timing, "iter": np.array(iters)}
    return ctl, log


def time_mpc(problems: Sequence[Problem], cfg: MPCConfig, vehicle: VehicleConfig, skip: int = 1) -> dict:
    """Replay problems through a fresh MPCSolver. Returns {'mpc_step_ms', 'linearize_ms', 'qp_ms',
    'extract_ms', 'osqp_iter', 'status_counts'}; the first ``skip`` (cold start) are left out."""
    solver = MPCSolver(cfg, vehicle)
    t = {"total": [], "linearize": [], "qp": [], "extract": []}
    iters, counts = [], {}
    for i, (x0, x_ref, psi, el, v_ugv) in enumerate(problems):
        sol = solver.solve(x0, x_ref, psi, elapsed_s=el, ugv_speed=v_ugv)
        counts[sol.status] = counts.get(sol.status, 0) + 1
        if i >= skip:
            for k in t:
                t[k].append(sol.timing_ms[k])
            iters.append(sol.iterations)
    return {"mpc_step_ms": summarize_ms(t["total"]), "linearize_ms": summarize_ms(t["linearize"]),
            "qp_ms": summarize_ms(t["qp"]), "extract_ms": summarize_ms(t["extract"]),
            "osqp_iter": summarize_ms(iters), "status_counts": counts}


def time_ipopt(problems: Sequence[Problem], cfg: MPCConfig, vehicle: VehicleConfig, skip: int = 1) -> dict:
    """Replay problems (consecutive, so the warm start is meaningful) through IpoptMPC."""
    ip = IpoptMPC(MPCSolver(cfg, vehicle))
    times, iters, fails = [], [], 0
    for i, (x0, x_ref, psi, el, v_ugv) in enumerate(problems):
        _, _, info = ip.solve(x0, x_ref, psi, elapsed_s=el, ugv_speed=v_ugv)
        fails += not info["success"]
        if i >= skip:
            times.append(info["time_ms"]); iters.append(info["iter"])
    return {"ipopt_step_ms": summarize_ms(times), "ipopt_iter": summarize_ms(iters), "ipopt_failures": fails}


def bench_ipopt(problems: Sequence[Problem], n_steps: int = 200, vehicle_path: str = "vehicle.yaml",
                method: str = "copa", start: int | None = None) -> dict:
    """IPOPT step time on ``n_steps`` consecutive recorded problems (from
    ``MPCController(record=True).problems`` of a closed loop), by default starting after the
    first 3 s (300 steps) or as late as the record allows. Returns summarize_ms's dict plus
    'iter_p50', 'failures' and 'start'."""
    vehicle = load_vehicle(vehicle_path)
    cfg = load_mpc_config(method)
    if start is None:
        start = min(300, max(len(problems) - n_steps, 0))
    window = list(problems[start:start + n_steps])
    r = time_ipopt(window, cfg, vehicle)
    out = dict(r["ipopt_step_ms"])
    out.update({"iter_p50": r["ipopt_iter"]["p50"], "failures": r["ipopt_failures"], "start": start})
    return out


def bench(method: str = "copa", n_steps: int = 2000, ipopt_steps: int = 200, pin: bool = True) -> dict:
    """Pure-model closed loop (n_steps at 100 Hz) timed live, replayed for IPOPT on a window."""
    cpu = pin_to_one_core() if pin else None
    vehicle = load_vehicle()
    cfg = load_mpc_config(method)
    ctl, log = model_closed_loop(method, n_steps, cfg=cfg, vehicle=vehicle)
    live = {k: summarize_ms([d[k] for d in log["timing_ms"][1:]]) for k in ("total", "linearize", "qp", "extract")}
    counts = {s: log["status"].count(s) for s in set(log["status"])}
    out = {"method": method, "cpu": cpu, "steps": n_steps, "mpc_step_ms": live["total"],
           "mpc_split_ms": {k: live[k] for k in ("linearize", "qp", "extract")},
           "osqp_iter": summarize_ms(log["iter"][1:]), "status_counts": counts,
           "compiled": ctl.solver.lin.compiled}
    if ipopt_steps > 0:
        start = min(300, max(len(ctl.problems) - ipopt_steps, 0))
        window = ctl.problems[start:start + ipopt_steps]
        out.update(time_ipopt(window, cfg, vehicle))
        out["speedup_p50"] = out["ipopt_step_ms"]["p50"] / out["mpc_step_ms"]["p50"]
    return out


def main(argv: Sequence[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description="Time the RTI MPC step against IPOPT (pure-model loop).")
    ap.add_argument("--method", default="copa")
    ap.add_argument("--steps", type=int, default=2000)
    ap.add_argument("--ipopt-steps", type=int, default=200)
    ap.add_argument("--no-pin", action="store_true")
    a = ap.parse_args(argv)
    print(json.dumps(bench(a.method, a.steps, a.ipopt_steps, pin=not a.no_pin), indent=2))


if __name__ == "__main__":
    main()
