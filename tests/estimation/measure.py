"""The estimator's design measurements (the table in uav_agent/estimation/README.md).

Run from the repository root: ``python tests/estimation/measure.py [--seeds 3]`` (a few minutes:
each variant flies the 20 s trial of conftest.py once per seed, plus three 1 s dropouts). Not a
test: it prints a Markdown table of each variant of the filter against the default.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from conftest import feed  # noqa: E402

from common.config import load_vehicle  # noqa: E402
from common.model import ModelParams  # noqa: E402
from uav_agent.estimation import load_estimator_config  # noqa: E402

DROPOUTS = (5.0, 10.0, 16.0)  # straight at 2 m/s; the UGV starts turning; it speeds up and stops turning


def trial_series(vehicle):
    from experiments.trial import controller_factory
    from sim.closed_loop import run_trial
    from sim.config import load_sim_config
    from sim.scenario import load_scenario

    scenario = load_scenario("scenarios/circle_demo.yaml").model_copy(update={"duration_s": 20.0})
    return run_trial(scenario, controller_factory("copa", vehicle), vehicle, load_sim_config(), record=True).series


def evaluate(s, vehicle, params, cfg, seeds, **kw) -> dict:
    rows = []
    for seed in range(seeds):
        log = feed(s, vehicle, params, cfg, seed=seed, **kw)
        m = log.t > 2.0
        e = log.x[m, 0:3] - log.truth_p[m]
        row = {
            "rmse_cm": 100 * np.sqrt(np.mean(np.sum(e ** 2, axis=1))),
            "nees": np.mean(np.sum((e / log.sigma[m, 0:3]) ** 2, axis=1)) / 3,
            "yaw_deg": np.degrees(np.sqrt(np.mean(log.yaw_err_rad()[m] ** 2))),
            "raw_cm": 100 * np.sqrt(np.nanmean(np.square(log.raw_err))) if not kw.get("at_arrival") else np.nan,
        }
        for d0 in DROPOUTS:
            ld = feed(s, vehicle, params, cfg, seed=seed, dropout=(d0, d0 + 1.0), **kw)
            md = (ld.t >= d0) & (ld.t < d0 + 1.2)
            row[f"drop{d0:g}"] = ld.pos_err()[md].max()
        rows.append(row)
    out = {k: float(np.mean([r[k] for r in rows])) for k in rows[0]}
    for d0 in DROPOUTS:  # worst seed
        out[f"drop{d0:g}"] = float(np.max([r[f"drop{d0:g}"] for r in rows]))
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=3, help="noise seeds per variant (default 3)")
    a = ap.parse_args()
    vehicle = load_vehicle()
    params = ModelParams.from_config(vehicle.camera, vehicle.gimbal)
    s = trial_series(vehicle)
    base = load_estimator_config()
    variants = [
        ("default", base, {}),
        ("no acceleration bias", base.model_copy(update={"accel_bias": False}), {}),
        ("no frame angular-acceleration jump", base.model_copy(update={"frame_angular_acceleration": False}), {}),
        ("commanded body rates", base, {"measured_rates": False}),
        ("refilter (exact delayed update)", base.model_copy(update={"delayed_update": "refilter"}), {}),
        ("poses applied at arrival", base, {"at_arrival": True}),
    ]
    print(f"| variant ({a.seeds} seeds) | pos RMSE cm | NEES/3 | yaw RMSE deg | "
          + " | ".join(f"1 s dropout at {d:g} s, max m" for d in DROPOUTS) + " |")
    print("|---|---|---|---|" + "---|" * len(DROPOUTS))
    raw = None
    for name, cfg, kw in variants:
        r = evaluate(s, vehicle, params, cfg, a.seeds, **kw)
        raw = r["raw_cm"] if raw is None else raw
        print(f"| {name} | {r['rmse_cm']:.2f} | {r['nees']:.2f} | {r['yaw_deg']:.2f} | "
              + " | ".join(f"{r[f'drop{d:g}']:.3f}" for d in DROPOUTS) + " |", flush=True)
    print(f"\nraw pose (one frame inverted through the true gimbal angle): position RMSE {raw:.2f} cm")


if __name__ == "__main__":
    main()
