"""The ablation's statistics: McNemar on the paired outcomes, the command changes of a schedule
and the errors and body rates after each (pure functions of rows and series)."""

from __future__ import annotations

import math

import numpy as np

PREDICTOR_PAIR = ("zoh", "tcn")
EXCEEDANCE_THRESHOLDS_M = (0.6, 0.8, 1.0)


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
    """Per change inside the trial: max tracking error (m) in [t_c, t_c + error_window_s] and peak
    |pitch|, |roll| body rates (rad/s, FLU y and x) in [t_c, t_c + rate_window_s]."""
    t = series["t"]
    err = np.linalg.norm(series["p_B_in_N"] - series["p_ref"], axis=1)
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


def summarize(rows: list[dict]) -> dict:
    """Paired successes, discordant pairs, McNemar, mean RMSE, exceedance rates per predictor."""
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
