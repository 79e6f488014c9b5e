"""A tuning folder's outputs: ``<study>/best.yaml`` (the best trial's full MPC config, the file
``--weights`` takes), ``<study>/trials.csv`` (one line per complete trial: loss, terms,
parameters), ``convergence.png`` (reciprocal loss against trial number, one colour per study,
with the best-so-far line, as the paper's figure) and ``report.md`` (every COPA study of the
storage: its settings, cost, best loss and parameters beside the base config's)."""

from __future__ import annotations

import csv
import datetime as _dt
import math
import os
from pathlib import Path

import yaml

from experiments.tuning.loss import D_NORM_PX, TERMS, W_FAIL, W_FOV, W_UV, composite_loss
from experiments.tuning.space import units

SETTINGS_ATTR = "copa_tune"  # the study's user attribute holding its settings (TuneSettings dict)


def write_best_yaml(path: Path, cfg, header: list[str]) -> Path:
    """The full MPC config as YAML (loads with ``uav_agent.control.config.load_mpc_config``)."""
    text = "".join(f"# {line}\n" for line in header) + yaml.safe_dump(cfg.model_dump(mode="json"), sort_keys=False)
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text(text)
    os.replace(tmp, path)
    return path


def trial_terms(store_rows: dict[int, list[dict]], number: int, never_visible_px: float) -> dict | None:
    rows = store_rows.get(number)
    if not rows:
        return None
    return composite_loss(rows, never_visible_px)[1]


def rows_by_trial(folder: Path, K: int) -> dict[int, list[dict]]:
    """{trial number: its K scenario rows} from a study folder's store (complete trials only)."""
    from experiments.store import ResultStore

    store = ResultStore(folder)
    if not (folder / "trials.jsonl").exists():
        return {}
    store.reload()
    out: dict[int, dict[int, dict]] = {}
    for key in store.keys():
        t, s = key.split("/")
        out.setdefault(int(t[1:]), {})[int(s[1:])] = store.scalars(key)
    return {n: [d[k] for k in range(K)] for n, d in out.items() if all(k in d for k in range(K))}


def write_trials_csv(path: Path, study, rows: dict[int, list[dict]], never_visible_px: float) -> None:
    from optuna.trial import TrialState

    trials = study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,))
    names = sorted({k for t in trials for k in t.params})
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["number", "loss", *TERMS, *names])
        for t in sorted(trials, key=lambda t: t.number):
            terms = trial_terms(rows, t.number, never_visible_px) or {}
            w.writerow([t.number, t.value, *[terms.get(k) for k in TERMS], *[t.params.get(n) for n in names]])


def convergence_plot(studies: list, path: Path) -> Path:
    """Reciprocal loss of every complete trial against its number, and the best so far, per study."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from optuna.trial import TrialState

    from experiments.plots import COLORS

    fig, ax = plt.subplots(figsize=(7, 4), constrained_layout=True)
    for study in studies:
        trials = sorted(study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,)), key=lambda t: t.number)
        if not trials:
            continue
        method = study.user_attrs.get(SETTINGS_ATTR, {}).get("method", "")
        color = COLORS.get(method)
        n = [t.number for t in trials]
        inv = [1.0 / t.value if t.value and t.value > 0 else math.nan for t in trials]
        best, run = [], -math.inf
        for v in inv:
            run = max(run, v) if math.isfinite(v) else run
            best.append(run)
        ax.scatter(n, inv, s=12, alpha=0.45, color=color)
        ax.step(n, best, where="post", color=color, lw=1.6, label=f"{study.study_name} (best {max(best):.3f})")
    ax.set_xlabel("trial")
    ax.set_ylabel("1 / loss (higher is better)")
    ax.set_title("Optuna TPE convergence (reciprocal composite loss)", fontsize=10)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.savefig(path, dpi=140)
    plt.close(fig)
    return path


def _fmt(v, spec=".4g") -> str:
    return "---" if v is None or (isinstance(v, float) and not math.isfinite(v)) else format(v, spec)


def study_section(study, folder: Path) -> list[str]:
    from optuna.trial import TrialState

    s = study.user_attrs.get(SETTINGS_ATTR, {})
    trials = study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,))
    lines = [f"## {study.study_name} ({s.get('method', '?')})", ""]
    if not trials:
        return lines + ["No complete trial yet.", ""]
    best = min(trials, key=lambda t: t.value)
    K = int(s.get("scenarios", 0))
    rows = rows_by_trial(folder / study.study_name, K) if K else {}
    never = float(s.get("never_visible_px", 400.0))
    starts = [t.datetime_start for t in trials if t.datetime_start]
    ends = [t.datetime_complete for t in trials if t.datetime_complete]
    span = (max(ends) - min(starts)).total_seconds() if starts and ends else math.nan
    sim_s = sum(r.get("wall_s") or 0.0 for rs in rows.values() for r in rs)
    base = s.get("base_params", {})
    rng = s.get("space", {})
    unit = units(s["method"]) if s.get("method") else {}
    terms = trial_terms(rows, best.number, never)
    lines += [
        f"{len(trials)} complete trials on {K} scenarios ({s.get('scenario')}, seed {s.get('seed')}, "
        f"duration {s.get('duration_s') or 'the scenario'} s, predictor {s.get('predictor')}); "
        f"first to last trial {span:.0f} s wall, {sim_s:.0f} s of simulation (sum of the trials' wall times).",
        "",
        f"Best: trial {best.number}, loss {best.value:.4f} (1/loss {1.0 / best.value:.3f})"
        + (f": RMSE {terms['rmse_m']:.3f} m, mean image distance {terms['mean_image_distance_px']:.1f} px, "
           f"FOV-exit fraction {terms['fov_exit_fraction']:.4f}, failed {terms['failed']:.2f}" if terms else "")
        + f". Base config (trial 0): loss {_fmt(next((t.value for t in trials if t.number == 0), None))}.",
        "",
        _envelope_line(rows.get(best.number)),
        "",
        f"Weights file: `{study.study_name}/best.yaml` (`--weights {folder}/{study.study_name}/best.yaml`).",
        "",
        "| parameter | unit | range searched | base | best |",
        "|---|---|---|---|---|",
    ]
    for name in sorted(best.params):
        lo_hi = rng.get(name)
        lines.append(f"| {name} | {unit.get(name, '')} | {_fmt(lo_hi[0]) + ' .. ' + _fmt(lo_hi[1]) if lo_hi else '---'} | "
                     f"{_fmt(base.get(name))} | {_fmt(best.params[name])} |")
    return lines + [""]


def _envelope_line(rows: list[dict] | None) -> str:
    """The best trial's envelope on its scenarios (``experiments.envelope``), one line."""
    from experiments.envelope import summarize_envelope

    e = summarize_envelope(rows or [])
    if e is None:
        return "Envelope of the best trial: not recorded (simulations stored before it was)."
    pct = lambda v: "---" if v is None else f"{100.0 * v:.2f} %"  # noqa: E731
    return (f"Envelope of the best trial (0.1 s windows, `experiments/envelope.py`): the UAV over the envelope "
            f"(configs/vehicle.yaml) in {pct(e['uav_over_fraction'])} of {e['windows']} windows (peak {e['uav_accel_peak_m_s2']:.1f} m/s^2), "
            f"the UGV in {pct(e['ugv_over_fraction'])}; of the UAV's, {pct(e['uav_over_after_ugv_fraction'])} with "
            "the UGV over in the same window or the 1 s before.")


def write_report(folder: Path, studies: list, prov: dict | None = None) -> Path:
    convergence_plot(studies, folder / "convergence.png")
    lines = [
        "# Tuning: Optuna TPE on the paper's composite loss",
        "",
        f"loss = RMSE + {W_UV:g} · mean_image_distance / {D_NORM_PX:g} px + {W_FOV:g} · fov_exit_fraction + "
        f"{W_FAIL:g} · failed, averaged over each study's shared scenarios "
        "(`experiments/tuning/loss.py`: fov_exit_fraction = 1 - visibility rate; failed = Out-of-Range or crashed; "
        "an Out-of-Range trial keeps the RMSE of the part it flew).",
        "Search spaces: `experiments/tuning/space.py` (log-uniform, one decade each side of the base config; "
        "trial 0 is the base config).",
        "",
        "![convergence](convergence.png)",
        "",
    ]
    for study in studies:
        lines += study_section(study, folder)
    from experiments.summary import provenance_line

    lines.append(f"Written {_dt.datetime.now().isoformat(timespec='seconds')}. {provenance_line(prov)}")
    (folder / "report.md").write_text("\n".join(lines) + "\n")
    return folder / "report.md"
