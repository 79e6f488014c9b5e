"""The ablation's ``report.md`` (ours beside the paper's numbers)."""

from __future__ import annotations

import math

from experiments.envelope import report_lines
from experiments.summary import provenance_line


def report(s: dict) -> str:
    n = s["trials"]
    pct = lambda k: 100.0 * s[k] / n if n else math.nan  # noqa: E731
    cfg = s["config"]
    ex = s["exceedance_rate"]
    lines = [
        "# Ablation: COPA with ZOH vs with the TCN predictor",
        "",
        f"{n} paired trials (seed {cfg['seed']}, scenario `{cfg['scenario']}`, duration "
        f"{cfg['duration_s'] or 'scenario default'} s), wall {cfg['wall_s']:.0f} s with "
        f"{('the Dask cluster ' + cfg['scheduler']) if cfg.get('scheduler') else str(cfg['workers']) + ' workers'} "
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
    ]
    if s.get("envelope"):
        lines += report_lines(s["envelope"], {"zoh": "COPA, ZOH", "tcn": "COPA, TCN"})
    lines += [
        provenance_line(s.get("provenance")),
        "",
        "Figures: `ablation_panels.png` (a-d of the paper's ablation figure), `transition.png`.",
        "",
    ]
    return "\n".join(lines)
