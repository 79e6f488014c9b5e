"""``copa experiment ablation``: COPA with ZOH against COPA with the TCN (paper, "Ablation Study").

Trials: ``--trials`` shared randomized scenarios (``sim.scenario.random_trial_scenario`` of
``scenarios/random.yaml``: new UGV speed and yaw-rate commands every 10 s, 1 m relative circle),
each flown twice, with the ZOH and with the TCN predictor: paired by construction (same UGV
commands, initial perturbation and noise).

Statistics: successes of each; the discordant pairs (one succeeds, the other not) and the
continuity-corrected McNemar test chi2 = (|b - c| - 1)^2 / (b + c), 1 degree of freedom; mean
RMSE (Out-of-Range trials excluded, as ``experiments.summary.method_summary``).

Per trial the worker also measures, for each command change of the schedule (a "motion change"
at t_c with |dv_x| and |dw_z| the commanded speed and yaw-rate steps, after the envelope's
clipping): the maximum tracking error in [t_c, t_c + error_window_s] and the peak |pitch rate| and
|roll rate| (body rates, FLU y and x) in [t_c, t_c + rate_window_s] (2 s). Figures:

- ``ablation_panels.png``: (a) paired reduction (ZOH - TCN) of the post-change maximum error,
  binned by |dv_x| and |dw_z|; (b) exceedance rate of the trial's maximum error at 0.6/0.8/1.0 m;
  (c), (d) peak pitch- and roll-rate differences (ZOH - TCN) within 2 s of a change;
- ``transition.png`` (``--no-transition`` skips it): one scripted deceleration-and-turn: the TCN's
  and ZOH's predictions of a_x and w_z against the truth, the MPC-planned pitch over the horizon,
  and the UGV trajectories the two predictions imply.

Outputs: ``summary.json`` (keys of the issue + extras), ``trials.csv``, ``events.csv``, the PNGs,
``report.md``.
"""

from __future__ import annotations

import argparse
import math
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from experiments.runner import default_workers

PREDICTOR_PAIR = ("zoh", "tcn")
EXCEEDANCE_THRESHOLDS_M = (0.6, 0.8, 1.0)
DV_BINS_M_S = (0.0, 2.0, 4.0, 6.0, 10.0)
DW_BINS_RAD_S = (0.0, 0.5, 1.0, 2.0)
TRANSITION_CAPTURE_DELAY_S = 0.3  # prediction shown this long after the onset (the TCN has seen it)


def register_ablation(exp_sub: argparse._SubParsersAction) -> None:
    """Add ``ablation`` to the ``copa experiment`` subcommands."""
    p = exp_sub.add_parser("ablation", help="COPA with ZOH vs with the TCN predictor on paired random trials (McNemar)")
    p.add_argument("--trials", type=int, default=200)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", type=Path, required=True)
    p.add_argument("--workers", type=int, default=default_workers(), help="parallel trial processes (default: all cores)")
    p.add_argument("--duration", type=float, default=None, help="override the trial duration (s; scenario: 120)")
    p.add_argument("--scenario", default="scenarios/random.yaml", help="base scenario of the randomized trials")
    p.add_argument("--model", type=Path, default=None, help="TCN checkpoint (default: the shipped model)")
    p.add_argument("--vehicle", default="vehicle.yaml")
    p.add_argument("--sim-config", default="sim.yaml")
    p.add_argument("--error-window", type=float, default=5.0, help="s after a change for its maximum error")
    p.add_argument("--rate-window", type=float, default=2.0, help="s after a change for the peak body rates")
    p.add_argument("--no-transition", action="store_true", help="skip the transition figure")
    from experiments.commands import add_ugv_motion_option

    # the deployed signal chain: the TCN is trained on, and on the robot fed with, the UGV agent's odometry
    add_ugv_motion_option(p, default="odometry")
    p.set_defaults(func=run_ablation)


# --------------------------------------------------------------------------------------------
# Statistics
# --------------------------------------------------------------------------------------------


def mcnemar(b: int, c: int) -> tuple[float, float]:
    """Continuity-corrected McNemar test on b, c discordant pairs: (chi2, p), 1 dof."""
    from scipy.stats import chi2 as chi2_dist

    if b + c == 0:
        return 0.0, 1.0
    stat = (abs(b - c) - 1.0) ** 2 / (b + c)
    return float(stat), float(chi2_dist.sf(stat, 1))


def motion_changes(schedule: list[tuple[float, float, float]], speed_max: float, yaw_max: float) -> list[tuple[float, float, float]]:
    """[(t_c, |dv_x|, |dw_z|)] of the command changes after t = 0 (commands clipped to the envelope)."""
    out = []
    for (t0, s0, w0), (t1, s1, w1) in zip(schedule, schedule[1:]):
        ds = abs(np.clip(s1, -speed_max, speed_max) - np.clip(s0, -speed_max, speed_max))
        dw = abs(np.clip(w1, -yaw_max, yaw_max) - np.clip(w0, -yaw_max, yaw_max))
        out.append((float(t1), float(ds), float(dw)))
    return out


def event_stats(series: dict, changes, error_window_s: float, rate_window_s: float) -> list[dict]:
    """Per change inside the trial: max tracking error and peak |pitch|, |roll| rates after it."""
    t = series["t"]
    err = np.linalg.norm(series["p_rel"] - series["p_ref"], axis=1)
    om = series.get("omega_B")
    rows = []
    for t_c, dv, dw in changes:
        if t_c + error_window_s > t[-1]:
            continue
        m_err = (t >= t_c) & (t <= t_c + error_window_s)
        m_rate = (t >= t_c) & (t <= t_c + rate_window_s)
        rows.append({
            "t_c": t_c, "dv": dv, "dw": dw,
            "max_error_m": float(np.nanmax(err[m_err])),
            "peak_pitch_rate": float(np.nanmax(np.abs(om[m_rate, 1]))) if om is not None else math.nan,
            "peak_roll_rate": float(np.nanmax(np.abs(om[m_rate, 0]))) if om is not None else math.nan,
        })
    return rows


# --------------------------------------------------------------------------------------------
# Jobs
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class AblationJob:
    """One (predictor, trial): a picklable job for ``experiments.runner.run_parallel``."""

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


def run_ablation_job(job: AblationJob) -> dict:
    """Run the trial (``sim.closed_loop.run_trial``, COPA with ``make_predictor(job.predictor)``);
    return the trial's metrics row with its max error and its motion-change events."""
    from experiments.trial import simulate

    vehicle, scenario, result = simulate(job, record=True, model_path=job.model_path)
    s = result.series
    err = np.linalg.norm(s["p_rel"] - s["p_ref"], axis=1)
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
    }


def describe(job: AblationJob, row: dict) -> str:
    return f"{job.predictor} #{job.trial}: {row['outcome']} rmse {row['rmse_m']:.2f} m, max err {row['max_error_m']:.2f} m"


def build_jobs(args) -> list[AblationJob]:
    from experiments.trial import load_base_scenario
    from sim.scenario import random_trial_scenario

    base = load_base_scenario(args.scenario, args.duration)
    model = str(args.model) if args.model is not None else None
    jobs = []
    for j in range(args.trials):
        sc = random_trial_scenario(base, j, args.seed).model_dump()
        for p in PREDICTOR_PAIR:
            jobs.append(AblationJob(p, sc, j, args.vehicle, args.sim_config, model, args.error_window, args.rate_window,
                                    ugv_motion=args.ugv_motion))
    return jobs


# --------------------------------------------------------------------------------------------
# Summary
# --------------------------------------------------------------------------------------------


def summarize(rows: list[dict]) -> dict:
    from experiments.summary import method_summary

    by = {p: {r["trial"]: r for r in rows if r["predictor"] == p} for p in PREDICTOR_PAIR}
    trials = sorted(set(by["zoh"]) & set(by["tcn"]))
    ok = {p: {t: by[p][t]["outcome"] == "success" for t in trials} for p in PREDICTOR_PAIR}
    b = sum(1 for t in trials if ok["tcn"][t] and not ok["zoh"][t])
    c = sum(1 for t in trials if ok["zoh"][t] and not ok["tcn"][t])
    chi2, p = mcnemar(b, c)
    ms = {q: method_summary([by[q][t] for t in trials]) for q in PREDICTOR_PAIR}
    exceed = {q: {f"{th:.1f}": float(np.mean([by[q][t]["max_error_m"] > th for t in trials])) if trials else math.nan
                  for th in EXCEEDANCE_THRESHOLDS_M} for q in PREDICTOR_PAIR}
    return {
        "trials": len(trials),
        "zoh_successes": sum(ok["zoh"].values()),
        "tcn_successes": sum(ok["tcn"].values()),
        "discordant_favor_tcn": b,
        "discordant_favor_zoh": c,
        "mcnemar_chi2": chi2,
        "p_value": p,
        "rmse_mean_zoh_m": ms["zoh"]["rmse_mean_m"],
        "rmse_mean_tcn_m": ms["tcn"]["rmse_mean_m"],
        "exceedance_rate": exceed,
        "max_error_mean_m": {q: float(np.mean([by[q][t]["max_error_m"] for t in trials])) if trials else math.nan
                             for q in PREDICTOR_PAIR},
        "outcomes": {q: {k: ms[q][k] for k in ("successes", "out_of_fov", "out_of_range", "failed")} for q in PREDICTOR_PAIR},
        "controller_ms_p50": {q: ms[q]["controller_ms_p50"] for q in PREDICTOR_PAIR},
    }


def paired_events(rows: list[dict]) -> list[dict]:
    """Events of the same (trial, t_c) under both predictors: differences ZOH - TCN."""
    ev = {}
    for r in rows:
        for e in r["events"]:
            ev.setdefault((r["trial"], e["t_c"]), {})[r["predictor"]] = e
    out = []
    for (trial, t_c), d in sorted(ev.items()):
        if "zoh" in d and "tcn" in d:
            z, t = d["zoh"], d["tcn"]
            out.append({"trial": trial, "t_c": t_c, "dv": z["dv"], "dw": z["dw"],
                        "max_error_zoh_m": z["max_error_m"], "max_error_tcn_m": t["max_error_m"],
                        "d_max_error_m": z["max_error_m"] - t["max_error_m"],
                        "d_peak_pitch_rate": z["peak_pitch_rate"] - t["peak_pitch_rate"],
                        "d_peak_roll_rate": z["peak_roll_rate"] - t["peak_roll_rate"]})
    return out


def event_exceedance(events: list[dict]) -> dict:
    """Share of the paired command changes whose maximum error in the error window exceeds each
    threshold, per predictor (the trial-level rate saturates when every trial has one hard change)."""
    out = {}
    for q in PREDICTOR_PAIR:
        e = np.array([ev[f"max_error_{q}_m"] for ev in events], dtype=float)
        e = e[np.isfinite(e)]
        out[q] = {f"{th:.1f}": float(np.mean(e > th)) if e.size else math.nan for th in EXCEEDANCE_THRESHOLDS_M}
    return out


def run_ablation(args) -> int:
    from experiments.runner import run_parallel
    from experiments.summary import write_json, write_rows_csv

    if args.trials < 1:
        raise SystemExit("--trials must be >= 1")
    out: Path = args.out
    out.mkdir(parents=True, exist_ok=True)
    jobs = build_jobs(args)
    t0 = time.perf_counter()
    rows = run_parallel(run_ablation_job, jobs, args.workers, f"ablation ({args.trials} trials x ZOH/TCN)", describe)
    wall = time.perf_counter() - t0
    summary = summarize(rows)
    events = paired_events(rows)
    summary["event_exceedance_rate"] = event_exceedance(events)
    summary["events"] = len(events)
    trial_wall = float(np.nanmean([r["wall_s"] for r in rows]))
    summary["config"] = {"trials": args.trials, "seed": args.seed, "scenario": str(args.scenario),
                         "duration_s": args.duration, "workers": args.workers, "wall_s": wall,
                         "trial_wall_s_mean": trial_wall, "model": str(args.model) if args.model else "shipped",
                         "error_window_s": args.error_window, "rate_window_s": args.rate_window,
                         "ugv_motion": args.ugv_motion or "configs/sim.yaml"}
    write_json(out / "summary.json", summary)
    write_rows_csv(out / "trials.csv", [{k: v for k, v in r.items() if k != "events"} for r in rows])
    write_rows_csv(out / "events.csv", events)
    figs = [ablation_panels(rows, events, out / "ablation_panels.png")]
    if not args.no_transition:
        figs.append(transition_figure(out / "transition.png", args.model, args.vehicle, args.sim_config, args.ugv_motion))
    (out / "report.md").write_text(report(summary))
    print((out / "report.md").read_text())
    print(f"wrote {out}/summary.json, trials.csv, events.csv, " + ", ".join(Path(f).name for f in figs) + ", report.md")
    return 0


def report(s: dict) -> str:
    n = s["trials"]
    pct = lambda k: 100.0 * s[k] / n if n else math.nan  # noqa: E731
    cfg = s["config"]
    ex = s["exceedance_rate"]
    lines = [
        "# Ablation: COPA with ZOH vs with the TCN predictor",
        "",
        f"{n} paired trials (seed {cfg['seed']}, scenario `{cfg['scenario']}`, duration "
        f"{cfg['duration_s'] or 'scenario default'} s), wall {cfg['wall_s']:.0f} s with {cfg['workers']} workers "
        f"(mean {cfg['trial_wall_s_mean']:.0f} s per trial); UGV-motion messages: {cfg.get('ugv_motion', 'configs/sim.yaml')}.",
        "",
        "| | ZOH | TCN | paper ZOH | paper TCN |",
        "|---|---|---|---|---|",
        f"| successes | {s['zoh_successes']}/{n} ({pct('zoh_successes'):.1f} %) | {s['tcn_successes']}/{n} "
        f"({pct('tcn_successes'):.1f} %) | 184/200 (92.0 %) | 195/200 (97.5 %) |",
        f"| mean RMSE (m) | {s['rmse_mean_zoh_m']:.3f} | {s['rmse_mean_tcn_m']:.3f} | 0.383 | 0.379 |",
    ]
    for th in ("0.6", "0.8", "1.0"):
        lines.append(f"| trials with max error > {th} m | {100 * ex['zoh'][th]:.1f} % | {100 * ex['tcn'][th]:.1f} % | | |")
    ev = s.get("event_exceedance_rate")
    if ev:
        for th in ("0.6", "0.8", "1.0"):
            lines.append(f"| command changes with max error > {th} m (of {s['events']}) | {100 * ev['zoh'][th]:.1f} % | "
                         f"{100 * ev['tcn'][th]:.1f} % | | |")
    lines += [
        "",
        f"Discordant pairs: {s['discordant_favor_tcn']} favor TCN, {s['discordant_favor_zoh']} favor ZOH; "
        f"McNemar (continuity-corrected) chi2(1) = {s['mcnemar_chi2']:.3f}, p = {s['p_value']:.3f} "
        "(paper: 16 vs 5, chi2 = 4.762, p = 0.029).",
        "",
        "Figures: `ablation_panels.png` (a-d of the paper's ablation figure), `transition.png`.",
        "",
    ]
    return "\n".join(lines)


# --------------------------------------------------------------------------------------------
# Figures
# --------------------------------------------------------------------------------------------


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def ablation_panels(rows: list[dict], events: list[dict], path: Path) -> Path:
    plt = _plt()
    fig, axes = plt.subplots(2, 2, figsize=(10, 7.5), constrained_layout=True)
    # (a) mean paired reduction of the post-change max error, binned by |dv_x| x |dw_z|
    ax = axes[0, 0]
    dvb, dwb = np.asarray(DV_BINS_M_S), np.asarray(DW_BINS_RAD_S)
    grid = np.full((len(dwb) - 1, len(dvb) - 1), np.nan)
    count = np.zeros_like(grid, dtype=int)
    if events:
        dv = np.array([e["dv"] for e in events])
        dw = np.array([e["dw"] for e in events])
        d = np.array([e["d_max_error_m"] for e in events])
        for i in range(len(dwb) - 1):
            for j in range(len(dvb) - 1):
                m = (dw >= dwb[i]) & (dw < dwb[i + 1] + (1e-9 if i == len(dwb) - 2 else 0)) & \
                    (dv >= dvb[j]) & (dv < dvb[j + 1] + (1e-9 if j == len(dvb) - 2 else 0))
                count[i, j] = int(m.sum())
                if m.any():
                    grid[i, j] = float(d[m].mean())
    lim = np.nanmax(np.abs(grid)) if np.isfinite(grid).any() else 1.0
    im = ax.imshow(grid, origin="lower", cmap="RdBu", vmin=-lim, vmax=lim, aspect="auto")
    for i in range(grid.shape[0]):
        for j in range(grid.shape[1]):
            if count[i, j]:
                ax.text(j, i, f"{grid[i, j]:+.3f}\nn={count[i, j]}", ha="center", va="center", fontsize=7)
    ax.set_xticks(np.arange(len(dvb) - 1), [f"{a:g}-{b:g}" for a, b in zip(dvb[:-1], dvb[1:])])
    ax.set_yticks(np.arange(len(dwb) - 1), [f"{a:g}-{b:g}" for a, b in zip(dwb[:-1], dwb[1:])])
    ax.set_xlabel(r"$|\Delta v_x|$ (m/s)")
    ax.set_ylabel(r"$|\Delta\omega_z|$ (rad/s)")
    ax.set_title("(a) max-error reduction, w/o TCN - w/ TCN (m)", fontsize=9)
    fig.colorbar(im, ax=ax, shrink=0.8)
    # (b) exceedance rate of the trial max error
    ax = axes[0, 1]
    ths = np.asarray(EXCEEDANCE_THRESHOLDS_M)
    for k, (p, color, label) in enumerate((("zoh", "tab:blue", "w/o TCN (ZOH)"), ("tcn", "tab:red", "w/ TCN"))):
        me = np.array([r["max_error_m"] for r in rows if r["predictor"] == p])
        rate = [float(np.mean(me > th)) if me.size else np.nan for th in ths]
        ax.bar(np.arange(len(ths)) + (k - 0.5) * 0.38, rate, 0.38, color=color, label=label)
    ax.set_xticks(np.arange(len(ths)), [f"> {t:.1f} m" for t in ths])
    ax.set_ylabel("proportion of trials")
    ax.set_title("(b) maximum tracking error exceedance", fontsize=9)
    ax.legend(fontsize=8)
    # (c), (d) peak body-rate differences within the rate window after a change
    for ax, key, binkey, bins, title, xl in (
        (axes[1, 0], "d_peak_pitch_rate", "dv", dvb, "(c) peak pitch-rate difference", r"$|\Delta v_x|$ (m/s)"),
        (axes[1, 1], "d_peak_roll_rate", "dw", dwb, "(d) peak roll-rate difference", r"$|\Delta\omega_z|$ (rad/s)"),
    ):
        data, labels = [], []
        for a, b in zip(bins[:-1], bins[1:]):
            vals = [e[key] for e in events if a <= e[binkey] <= b and math.isfinite(e[key])]
            data.append(vals if vals else [np.nan])
            labels.append(f"{a:g}-{b:g}\nn={len(vals)}")
        ax.boxplot(data, showfliers=False)
        ax.set_xticks(np.arange(1, len(labels) + 1), labels, fontsize=7)
        ax.axhline(0.0, color="k", lw=0.6)
        ax.set_xlabel(xl)
        ax.set_ylabel("w/o TCN - w/ TCN (rad/s)")
        ax.set_title(title + " within 2 s of a change", fontsize=9)
    fig.savefig(path, dpi=140)
    plt.close(fig)
    return path


class _RecordingPredictor:
    """Wraps a TargetMotionPredictor and keeps its primitives at every call (for the figure)."""

    def __init__(self, inner):
        self.inner = inner
        self.name, self.horizon, self.dt_s = inner.name, inner.horizon, inner.dt_s
        self.calls: list[tuple[float, float, np.ndarray, np.ndarray]] = []

    def reset(self) -> None:
        self.inner.reset()
        self.calls = []

    def predict(self, history, t_s):
        from common.model import target_motion_sequence

        if len(history) == 0:
            return self.inner.predict(history, t_s)
        v0, a, w = self.inner.predict_primitives(history, t_s)
        self.calls.append((float(t_s), float(v0), np.asarray(a, float), np.asarray(w, float)))
        return target_motion_sequence(float(v0), np.asarray(a, float), np.asarray(w, float), self.dt_s)


TRANSITION_SCENARIO = {
    "name": "transition-decel-turn",
    "duration_s": 14.0,
    "seed": 7,
    "ugv_motion": {"kind": "scripted", "commands": [
        {"t_s": 0.0, "speed_m_s": 6.0, "yaw_rate_rad_s": 0.0},
        {"t_s": 8.0, "speed_m_s": 2.0, "yaw_rate_rad_s": 0.8},
    ]},
    "reference": {"kind": "circle", "radius_m": 1.0, "rate_rad_s": 0.5, "height_m": 2.0},
    "initial": {"ugv_speed_m_s": 6.0},
}
TRANSITION_ONSET_S = 8.0


def transition_figure(path: Path, model_path=None, vehicle_path: str = "vehicle.yaml", sim_path: str = "sim.yaml",
                      ugv_motion: str | None = None) -> Path:
    """The scripted deceleration-and-turn under both predictors (module docstring)."""
    from common.config import load_vehicle
    from sim.closed_loop import run_trial
    from sim.config import load_sim_config
    from sim.scenario import Scenario
    from uav_agent.control.controllers import make_controller
    from uav_agent.prediction.factory import make_predictor

    vehicle = load_vehicle(vehicle_path)
    sim_cfg = load_sim_config(sim_path, ugv_motion)
    sc = Scenario.model_validate(TRANSITION_SCENARIO)
    t_cap = TRANSITION_ONSET_S + TRANSITION_CAPTURE_DELAY_S
    captured, series = {}, None
    for name in PREDICTOR_PAIR:
        rec = _RecordingPredictor(make_predictor(name, model_path=model_path))
        plans = {}

        def factory(ref, rec=rec, plans=plans):
            ctrl = make_controller("copa", ref, vehicle, predictor=rec)
            inner_step = ctrl.step

            def step(obs):
                cmd = inner_step(obs)
                if abs(obs.t_s - t_cap) < 0.5 * sim_cfg.rates.controller_period_s and ctrl.last_solution is not None:
                    plans["x"] = np.array(ctrl.last_solution.x)
                return cmd

            ctrl.step = step
            return ctrl

        res = run_trial(sc, factory, vehicle, sim_cfg, record=True)
        call = min(rec.calls, key=lambda c: abs(c[0] - t_cap))
        captured[name] = {"call": call, "plan": plans.get("x")}
        if series is None:
            series = res.series
    plt = _plt()
    fig, axes = plt.subplots(1, 4, figsize=(15, 3.6), constrained_layout=True)
    t = series["t"]
    m = (t >= TRANSITION_ONSET_S - 1.0) & (t <= t_cap + 2.2)
    colors = {"zoh": "tab:blue", "tcn": "tab:red"}
    labels = {"zoh": "constant (ZOH)", "tcn": "TCN"}
    dt = 0.1
    for ax, key, ci, ylabel in ((axes[0], "ugv_a_x", 2, r"$a_x$ (m/s$^2$)"), (axes[1], "ugv_omega_z", 3, r"$\omega_z$ (rad/s)")):
        ax.plot(t[m] - TRANSITION_ONSET_S, series[key][m], color="k", lw=1.2, label="truth")
        for name in PREDICTOR_PAIR:
            tc, _, a, w = captured[name]["call"]
            tk = tc + np.arange(len(a)) * dt - TRANSITION_ONSET_S
            ax.plot(tk, a if ci == 2 else w, color=colors[name], marker=".", label=labels[name])
        ax.axvline(0.0, color="gray", lw=0.6, ls="--")
        ax.set_xlabel("t (s) from the onset")
        ax.set_ylabel(ylabel)
        ax.legend(fontsize=7)
    axes[0].set_title(f"(a) predictions made at t = {TRANSITION_CAPTURE_DELAY_S:g} s", fontsize=9)
    ax = axes[2]
    for name in PREDICTOR_PAIR:
        x = captured[name]["plan"]
        if x is None:
            continue
        q = x[:, 6:10]
        pitch = np.degrees(np.arcsin(np.clip(2 * (q[:, 0] * q[:, 2] - q[:, 3] * q[:, 1]), -1, 1)))
        ax.plot(np.arange(len(pitch)) * dt, pitch, color=colors[name], marker=".", label=labels[name])
    ax.set_xlabel("horizon time (s)")
    ax.set_ylabel("planned pitch of B in N (deg)")
    ax.set_title("(b) MPC-planned pitch over the horizon", fontsize=9)
    ax.legend(fontsize=7)
    ax = axes[3]
    i0 = int(np.argmin(np.abs(t - t_cap)))
    p0, yaw0 = series["p_ugv_W"][i0], series["ugv_yaw"][i0]
    R = np.array([[math.cos(yaw0), math.sin(yaw0)], [-math.sin(yaw0), math.cos(yaw0)]])
    mt = (t >= t[i0]) & (t <= t[i0] + 2.0)
    truth_xy = (series["p_ugv_W"][mt, :2] - p0[:2]) @ R.T
    ax.plot(truth_xy[:, 0], truth_xy[:, 1], color="k", lw=1.2, label="truth")
    for name in PREDICTOR_PAIR:
        _, v0, a, w = captured[name]["call"]
        x, y, yaw, v = [0.0], [0.0], 0.0, v0
        for k in range(len(a)):
            x.append(x[-1] + v * math.cos(yaw) * dt)
            y.append(y[-1] + v * math.sin(yaw) * dt)
            v += a[k] * dt
            yaw += w[k] * dt
        ax.plot(x, y, color=colors[name], marker=".", label=labels[name])
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x in N at the prediction (m)")
    ax.set_ylabel("y (m)")
    ax.set_title("(c) predicted UGV trajectories over 2 s", fontsize=9)
    ax.legend(fontsize=7)
    fig.savefig(path, dpi=140)
    plt.close(fig)
    return path
