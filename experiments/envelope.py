"""The paper's flight envelope, measured: how often a trial's UAV, and its UGV, exceeded it.

The envelope is ``configs/vehicle.yaml``'s quadrotor ``speed_max_m_s`` (12) and ``accel_max_m_s2``
(3), the paper's simulation limits. A trial's series (one sample per controller period, 10 ms) are
cut into consecutive, non-overlapping windows of ``WINDOW_S`` (0.1 s) from t = 0; a last partial
window is dropped. Per window:

- speed (m/s): the time mean of |v_B_in_W| over the window (trapezoid over its periods);
- acceleration (m/s^2): |v(t_end) - v(t_start)| / 0.1 s, the norm of the window's mean
  acceleration vector (kinematic, in W, gravity excluded): a 0.1 s average of dv/dt, where the
  10 ms |dv/dt| of the ``accel`` series would count every jitter of the rate loop;
- the UGV's speed and acceleration, the same of v_N_in_W = v_x [cos yaw, sin yaw]: its inertial
  acceleration (a_x along x_N, v_x omega_z across), measured against the same limits, since a UAV
  holding a relative position has to match the UGV's motion (a UGV braking at 3 m/s^2 while
  turning at 3 m/s^2 sideways accelerates at 4.2 m/s^2).

A window is *over* if its speed exceeds speed_max or its acceleration accel_max (with a relative
slack of ``SLACK`` so that a UGV at exactly its 3 m/s^2 limit is not over). A UAV-over window is
*with the UGV* if the UGV is over in the same window, and *after the UGV* if the UGV was over in
that window or in the ``CAUSE_S`` (1 s) before it (the UAV follows with a lag): the likely cause.

``trial_envelope`` gives a trial's counts (row fields ``env_*``, computed in the worker so rows
carry no series); ``summarize_envelope`` adds them up per method; ``report_lines`` is the
reports' table.
"""

from __future__ import annotations

import math
from typing import Callable, Iterable

import numpy as np

WINDOW_S = 0.1
CAUSE_S = 1.0
SLACK = 1e-6

COUNT_FIELDS = ("env_windows", "env_uav_over", "env_uav_speed_over", "env_uav_accel_over", "env_ugv_over",
                "env_uav_over_with_ugv", "env_uav_over_after_ugv")
PEAK_FIELDS = ("env_uav_speed_peak_m_s", "env_uav_accel_peak_m_s2", "env_ugv_speed_peak_m_s",
               "env_ugv_accel_peak_m_s2")


def definition(speed_max_m_s: float, accel_max_m_s2: float) -> dict:
    """The envelope's definition as the summaries record it."""
    return {"window_s": WINDOW_S, "speed_max_m_s": speed_max_m_s, "accel_max_m_s2": accel_max_m_s2,
            "cause_window_s": CAUSE_S,
            "how": "consecutive 0.1 s windows from t = 0; speed = time mean of |v| in W; acceleration = "
                   "|v(end) - v(start)| / 0.1 s (mean acceleration vector, gravity excluded); UGV: the same "
                   "of v_N_in_W (a_x and v_x*omega_z), against the UAV's limits; a UAV-over window is 'with "
                   "the UGV' if the UGV is over in it, 'after the UGV' if the UGV was over in it or in the "
                   "1 s before"}


def samples_per_window(period_s: float) -> int:
    return max(1, int(round(WINDOW_S / period_s)))


def window_speed_accel(v_W: np.ndarray, period_s: float) -> tuple[np.ndarray, np.ndarray]:
    """Per window (W,): mean speed (m/s) and |mean acceleration| (m/s^2) of velocities v_W (K, 2|3)
    sampled every period_s (module docstring)."""
    v = np.asarray(v_W, dtype=float)
    if v.ndim != 2 or v.shape[1] not in (2, 3):
        raise ValueError(f"v_W must be (K, 2) or (K, 3), got {v.shape}")
    n = samples_per_window(period_s)
    W = (v.shape[0] - 1) // n if v.shape[0] else 0
    if W <= 0:
        return np.zeros(0), np.zeros(0)
    s = np.linalg.norm(v, axis=1)
    speed = (0.5 * (s[:-1] + s[1:]))[: W * n].reshape(W, n).mean(axis=1)
    ends = v[np.arange(W + 1) * n]
    accel = np.linalg.norm(np.diff(ends, axis=0), axis=1) / (n * period_s)
    return speed, accel


def ugv_velocity_in_W(v_x: np.ndarray, yaw_rad: np.ndarray) -> np.ndarray:
    """v_N_in_W (K, 2), m/s, from the UGV's forward speed and heading."""
    v_x, yaw = np.asarray(v_x, dtype=float), np.asarray(yaw_rad, dtype=float)
    return np.stack([v_x * np.cos(yaw), v_x * np.sin(yaw)], axis=1)


def _over(speed: np.ndarray, accel: np.ndarray, speed_max: float, accel_max: float):
    return speed > speed_max * (1 + SLACK), accel > accel_max * (1 + SLACK)


def _peak(a: np.ndarray) -> float:
    return float(np.nanmax(a)) if a.size else math.nan


def envelope_counts(v_uav_W: np.ndarray, v_ugv_W: np.ndarray, period_s: float, speed_max_m_s: float,
                    accel_max_m_s2: float) -> dict:
    """A trial's ``env_*`` fields from the UAV's and the UGV's velocities in W ((K, 2|3), same
    samples, every period_s)."""
    su, au = window_speed_accel(v_uav_W, period_s)
    sg, ag = window_speed_accel(v_ugv_W, period_s)
    if su.shape != sg.shape:
        raise ValueError("the UAV and UGV velocities must have the same samples")
    u_speed, u_accel = _over(su, au, speed_max_m_s, accel_max_m_s2)
    g_speed, g_accel = _over(sg, ag, speed_max_m_s, accel_max_m_s2)
    uav, ugv = u_speed | u_accel, g_speed | g_accel
    m = int(round(CAUSE_S / WINDOW_S))
    c = np.concatenate([[0], np.cumsum(ugv)])
    w = np.arange(ugv.size)
    recent = (c[w + 1] - c[np.maximum(w - m, 0)]) > 0  # UGV over in windows w-m .. w
    return {
        "env_windows": int(uav.size),
        "env_uav_over": int(uav.sum()),
        "env_uav_speed_over": int(u_speed.sum()),
        "env_uav_accel_over": int(u_accel.sum()),
        "env_ugv_over": int(ugv.sum()),
        "env_uav_over_with_ugv": int((uav & ugv).sum()),
        "env_uav_over_after_ugv": int((uav & recent).sum()),
        "env_uav_speed_peak_m_s": _peak(su),
        "env_uav_accel_peak_m_s2": _peak(au),
        "env_ugv_speed_peak_m_s": _peak(sg),
        "env_ugv_accel_peak_m_s2": _peak(ag),
    }


def trial_envelope(series: dict, period_s: float, speed_max_m_s: float, accel_max_m_s2: float) -> dict:
    """``envelope_counts`` of a recorded trial's series (``sim.closed_loop.TrialResult.series``,
    record=True: ``v_B_in_W``, ``ugv_v_x``, ``ugv_yaw``)."""
    return envelope_counts(series["v_B_in_W"], ugv_velocity_in_W(series["ugv_v_x"], series["ugv_yaw"]), period_s,
                           speed_max_m_s, accel_max_m_s2)


def _ratio(a: int, b: int):
    return a / b if b else None


def summarize_envelope(rows: Iterable[dict]) -> dict | None:
    """The rows' windows added up: fractions of windows over (UAV: speed or acceleration, each;
    UGV), the share of UAV-over windows with / after a UGV exceedance, trials with any UAV-over
    window, peaks. None if no row has the fields (rows stored before they existed)."""
    rows = [r for r in rows if r.get("env_windows") is not None]
    if not rows:
        return None
    tot = {k: int(sum(r[k] for r in rows)) for k in COUNT_FIELDS}
    n = tot["env_windows"]
    peaks = {k[len("env_"):]: max((r[k] for r in rows if r.get(k) is not None and math.isfinite(r[k])),
                                  default=None) for k in PEAK_FIELDS}
    return {
        "trials": len(rows),
        "windows": n,
        "uav_over_fraction": _ratio(tot["env_uav_over"], n),
        "uav_speed_over_fraction": _ratio(tot["env_uav_speed_over"], n),
        "uav_accel_over_fraction": _ratio(tot["env_uav_accel_over"], n),
        "ugv_over_fraction": _ratio(tot["env_ugv_over"], n),
        "uav_over_windows": tot["env_uav_over"],
        "uav_over_with_ugv_fraction": _ratio(tot["env_uav_over_with_ugv"], tot["env_uav_over"]),
        "uav_over_after_ugv_fraction": _ratio(tot["env_uav_over_after_ugv"], tot["env_uav_over"]),
        "trials_with_uav_over": sum(1 for r in rows if r["env_uav_over"] > 0),
        **peaks,
    }


def envelope_summary(rows: list[dict], group: Callable[[dict], str], groups: Iterable[str], speed_max_m_s: float,
                     accel_max_m_s2: float) -> dict:
    """A summary's ``envelope``: the definition and ``summarize_envelope`` per group (method)."""
    return {"definition": definition(speed_max_m_s, accel_max_m_s2),
            "methods": {g: summarize_envelope(r for r in rows if group(r) == g) for g in groups}}


def _pct(v) -> str:
    return "---" if v is None else f"{100.0 * v:.2f} %"


def _num(v, spec=".1f") -> str:
    return "---" if v is None or not math.isfinite(v) else format(v, spec)


def report_lines(env: dict, labels: dict[str, str] | None = None) -> list[str]:
    """The reports' envelope table (markdown lines) of an ``envelope_summary``."""
    d = env["definition"]
    lines = [
        f"## Envelope (UAV {d['speed_max_m_s']:g} m/s, {d['accel_max_m_s2']:g} m/s^2; {d['window_s']:g} s windows)",
        "",
        "Share of 0.1 s windows in which the UAV's mean speed or mean acceleration (in W) exceeded the envelope; "
        "the UGV's own motion (its inertial acceleration, a_x and v_x*omega_z) against the same limits; and of "
        "the UAV's over-windows, those with the UGV over in the same window / in it or the 1 s before "
        "(`experiments/envelope.py`).",
        "",
        "| method | windows | UAV over | speed | accel | UGV over | UAV-over with UGV over | ... or in the 1 s before | "
        "trials with UAV over | peak UAV accel (m/s^2) | peak UAV speed (m/s) | peak UGV accel (m/s^2) |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for m, s in env["methods"].items():
        name = (labels or {}).get(m, m)
        if s is None:
            lines.append(f"| {name} | no envelope data in the stored rows | | | | | | | | | | |")
            continue
        lines.append(
            f"| {name} | {s['windows']} | {_pct(s['uav_over_fraction'])} | {_pct(s['uav_speed_over_fraction'])} | "
            f"{_pct(s['uav_accel_over_fraction'])} | {_pct(s['ugv_over_fraction'])} | "
            f"{_pct(s['uav_over_with_ugv_fraction'])} | {_pct(s['uav_over_after_ugv_fraction'])} | "
            f"{s['trials_with_uav_over']}/{s['trials']} | {_num(s['uav_accel_peak_m_s2'])} | "
            f"{_num(s['uav_speed_peak_m_s'])} | {_num(s['ugv_accel_peak_m_s2'])} |")
    return lines + [""]
