"""``transition.png``: one scripted deceleration-and-turn flown by COPA with the ZOH and with the
TCN: the predictions of a_x and w_z against the truth, the MPC-planned pitch over the horizon, and
the UGV trajectories the two predictions imply. The predictions are recorded by a predictor
wrapper, the plan by a ``experiments.hooks.StepHook`` on the controller; time steps are the
predictor's ``dt_s`` (= the MPC's), the attitude is ``x[:, IX_Q]`` (``common.model``'s layout)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from common.model import IX_Q
from experiments.ablation.stats import PREDICTOR_PAIR

TRANSITION_CAPTURE_DELAY_S = 0.3  # prediction shown this long after the onset (the TCN has seen it)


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


def _pitch_deg(q_wxyz: np.ndarray) -> np.ndarray:
    """Pitch (ZYX Euler, deg) of (K, 4) scalar-first quaternions (``sim.metrics.body_pitch_rad``)."""
    from sim.metrics import body_pitch_rad

    return np.degrees(body_pitch_rad(q_wxyz))


def fly_transition(model_path=None, vehicle_path: str = "vehicle.yaml", sim_path: str = "sim.yaml",
                   ugv_motion: str | None = None, mpc: dict | None = None) -> tuple[dict, dict, float]:
    """Fly TRANSITION_SCENARIO with COPA under each predictor; returns ({predictor: {"call":
    (t_s, v0, a, w) of the prediction nearest the capture time, "plan": (H+1, 13) planned states
    or None}}, the first run's series, the MPC's step dt_s). The plan is kept by a ``StepHook``."""
    from common.config import load_vehicle
    from sim.closed_loop import run_trial
    from sim.config import load_sim_config
    from sim.scenario import Scenario
    from uav_agent.control.config import MPCConfig
    from uav_agent.control.controllers import make_controller
    from uav_agent.prediction.factory import make_predictor

    from experiments.hooks import StepHook

    vehicle = load_vehicle(vehicle_path)
    sim_cfg = load_sim_config(sim_path, ugv_motion)
    cfg = None if mpc is None else MPCConfig.model_validate(mpc)
    sc = Scenario.model_validate(TRANSITION_SCENARIO)
    t_cap = TRANSITION_ONSET_S + TRANSITION_CAPTURE_DELAY_S
    half_period = 0.5 * sim_cfg.rates.controller_period_s
    captured, series, dt_s = {}, None, None
    for name in PREDICTOR_PAIR:
        rec = _RecordingPredictor(make_predictor(name, model_path=model_path))
        plans: dict = {}

        def keep_plan(obs, cmd, ctrl, plans=plans):
            if abs(obs.t_s - t_cap) < half_period and ctrl.last_solution is not None:
                plans["x"] = np.array(ctrl.last_solution.x)

        def factory(ref, rec=rec, keep_plan=keep_plan):
            return StepHook(make_controller("copa", ref, vehicle, predictor=rec, cfg=cfg), keep_plan)

        res = run_trial(sc, factory, vehicle, sim_cfg, record=True)
        call = min(rec.calls, key=lambda c: abs(c[0] - t_cap))
        captured[name] = {"call": call, "plan": plans.get("x")}
        dt_s = rec.dt_s
        if series is None:
            series = res.series
    return captured, series, float(dt_s)


def transition_figure(path: Path, model_path=None, vehicle_path: str = "vehicle.yaml", sim_path: str = "sim.yaml",
                      ugv_motion: str | None = None, mpc: dict | None = None) -> Path:
    """The scripted deceleration-and-turn under both predictors (module docstring)."""
    from experiments.ablation.figures import _plt

    captured, series, dt = fly_transition(model_path, vehicle_path, sim_path, ugv_motion, mpc)
    t_cap = TRANSITION_ONSET_S + TRANSITION_CAPTURE_DELAY_S
    plt = _plt()
    fig, axes = plt.subplots(1, 4, figsize=(15, 3.6), constrained_layout=True)
    t = series["t"]
    m = (t >= TRANSITION_ONSET_S - 1.0) & (t <= t_cap + 2.2)
    colors = {"zoh": "tab:blue", "tcn": "tab:red"}
    labels = {"zoh": "constant (ZOH)", "tcn": "TCN"}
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
        pitch = _pitch_deg(x[:, IX_Q])
        ax.plot(np.arange(len(pitch)) * dt, pitch, color=colors[name], marker=".", label=labels[name])
    ax.set_xlabel("horizon time (s)")
    ax.set_ylabel("planned pitch of B in N (deg)")
    ax.set_title("(b) MPC-planned pitch over the horizon", fontsize=9)
    ax.legend(fontsize=7)
    ax = axes[3]
    i0 = int(np.argmin(np.abs(t - t_cap)))
    p0, yaw0 = series["p_N_in_W"][i0], series["ugv_yaw"][i0]
    R = np.array([[math.cos(yaw0), math.sin(yaw0)], [-math.sin(yaw0), math.cos(yaw0)]])
    mt = (t >= t[i0]) & (t <= t[i0] + 2.0)
    truth_xy = (series["p_N_in_W"][mt, :2] - p0[:2]) @ R.T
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
