"""``copa predictor record-sim``: simulated UGV-motion logs for training and evaluation.

The UGV plant (``sim.ugv.UGVPlant``, configs/vehicle.yaml) follows a randomized command profile
(``configs/predictor.yaml`` ``record_sim.profiles``: steps and ramps of speed and yaw rate at
random switching times); its wheel encoders (``sim.ugv.WheelEncoders``, noise from
configs/sim.yaml) are read at the UGV-motion rate and the UGV agent's estimator
(``ugv_agent.odometry.estimate_log``) turns the ticks into v_x, a_x, omega_z: the same signals,
noise and filter lag the robot streams to the UAV. The log (``uav_agent.prediction.data`` format)
keeps the ticks, the truth (``*_true``) and the command (``*_cmd``) as extra columns.

This module is a tool of the experiments side (it imports ``sim``); the agents never import it.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from uav_agent.prediction.config import PredictorConfig, ProfileConfig


def command_profile(profile: ProfileConfig, duration_s: float, dt_s: float, rng: np.random.Generator,
                    speed_max: float) -> tuple[np.ndarray, np.ndarray, list[float]]:
    """Speed (m/s) and yaw-rate (rad/s) commands (n,) on the grid k dt_s, k = 0..n-1, and the
    switching times (s). See ``ProfileConfig``."""
    n = int(round(duration_s / dt_s))
    t = np.arange(n) * dt_s
    speed = np.zeros(n)
    yaw = np.zeros(n)
    s_lo, s_hi = profile.speed_range_m_s
    s_hi = min(s_hi, speed_max)
    cur_s = float(rng.uniform(s_lo, s_hi))
    cur_w = float(rng.uniform(*profile.yaw_rate_range_rad_s))
    t0 = 0.0
    switches = [0.0]
    while t0 < duration_s:
        seg = float(rng.uniform(*profile.segment_s))
        t1 = min(t0 + seg, duration_s)
        new_s, new_w = cur_s, cur_w
        ch_s = rng.random() < profile.change_speed_probability
        ch_w = rng.random() < profile.change_yaw_probability
        if not (ch_s or ch_w):
            ch_s, ch_w = (True, False) if rng.random() < 0.5 else (False, True)
        if rng.random() < profile.stop_probability:
            new_s, new_w = 0.0, 0.0
        else:
            if ch_s:
                new_s = float(rng.uniform(s_lo, s_hi))
            if ch_w:
                new_w = 0.0 if rng.random() < profile.straight_probability else float(rng.uniform(*profile.yaw_rate_range_rad_s))
        ramp = float(rng.uniform(*profile.ramp_s)) if rng.random() < profile.ramp_probability else 0.0
        ramp = min(ramp, t1 - t0)
        i0, i1 = int(round(t0 / dt_s)), int(round(t1 / dt_s))
        seg_t = t[i0:i1] - t0
        frac = np.clip(seg_t / ramp, 0.0, 1.0) if ramp > 0.0 else np.ones_like(seg_t)
        speed[i0:i1] = cur_s + (new_s - cur_s) * frac
        yaw[i0:i1] = cur_w + (new_w - cur_w) * frac
        cur_s, cur_w = new_s, new_w
        t0 = t1
        switches.append(t0)
    return speed, yaw, switches[:-1]


def simulate_log(minutes: float, seed: int, profile_name: str | None = None, cfg: PredictorConfig | None = None,
                 vehicle_path: str = "vehicle.yaml", sim_path: str = "sim.yaml") -> dict[str, np.ndarray]:
    """Columns of a simulated log (module docstring): t, v_x, a_x, omega_z (estimates) + extras.

    Rows start at the first reading whose estimate is valid (the estimator's warm-up dropped)."""
    from common.config import load_vehicle
    from sim.config import load_sim_config
    from sim.ugv import UGVPlant, WheelEncoders
    from ugv_agent.odometry import estimate_log

    cfg = cfg or PredictorConfig()
    name = profile_name or cfg.record_sim.default_profile
    if name not in cfg.record_sim.profiles:
        raise ValueError(f"unknown profile {name!r}; configs/predictor.yaml record_sim.profiles has "
                         f"{sorted(cfg.record_sim.profiles)}")
    profile = cfg.record_sim.profiles[name]
    vehicle = load_vehicle(vehicle_path)
    sim_cfg = load_sim_config(sim_path)
    dt = sim_cfg.rates.physics_dt_s
    read_every = max(1, int(round(1.0 / (sim_cfg.rates.ugv_motion_hz * dt))))
    duration = float(minutes) * 60.0
    seeds = np.random.SeedSequence(int(seed)).spawn(2)
    rng_cmd, rng_enc = (np.random.default_rng(s) for s in seeds)
    speed_cmd, yaw_cmd, _ = command_profile(profile, duration, dt, rng_cmd, vehicle.ugv.speed_max_m_s)
    ugv = UGVPlant(vehicle.ugv, (0.0, 0.0), 0.0, v0_m_s=float(speed_cmd[0]), omega0_rad_s=float(yaw_cmd[0]))
    enc = WheelEncoders(vehicle.ugv, sim_cfg.encoders, rng_enc)
    n_reads = len(speed_cmd) // read_every
    cols = {k: np.zeros(n_reads) for k in ("t", "left_ticks", "right_ticks", "v_x_true", "a_x_true",
                                            "omega_z_true", "speed_cmd", "yaw_rate_cmd")}
    first = enc.read(ugv.state, 0.0)
    a_sum = 0.0
    k = 0
    for r in range(n_reads):
        a_sum = 0.0
        for _ in range(read_every):
            ugv.set_command(float(speed_cmd[k]), float(yaw_cmd[k]))
            st = ugv.step(dt)
            a_sum += st.a_x
            k += 1
        reading = enc.read(st, read_every * dt)
        cols["t"][r] = reading.stamp_s
        cols["left_ticks"][r] = reading.left_ticks - first.left_ticks
        cols["right_ticks"][r] = reading.right_ticks - first.right_ticks
        cols["v_x_true"][r] = st.v_x
        cols["a_x_true"][r] = a_sum / read_every  # mean acceleration over the reading period
        cols["omega_z_true"][r] = st.omega_z
        cols["speed_cmd"][r], cols["yaw_rate_cmd"][r] = ugv.command
    est = estimate_log(ugv=vehicle.ugv, stamp_s=cols["t"], left_ticks=cols["left_ticks"].astype(np.int64),
                       right_ticks=cols["right_ticks"].astype(np.int64))
    valid = np.asarray(est.valid, dtype=bool)
    if not valid.any():
        raise RuntimeError("the odometry produced no valid estimate")
    start = int(np.argmax(valid))
    out = {"t": est.stamp_s[start:], "v_x": est.v_x[start:], "a_x": est.a_x[start:], "omega_z": est.omega_z[start:]}
    for key, v in cols.items():
        if key != "t":
            out[key] = v[start:]
    bad = ~valid[start:]
    if bad.any():  # a reset inside the log would be a bug of the simulation (no gaps here)
        raise RuntimeError(f"the odometry reset inside the simulated log ({int(bad.sum())} invalid rows)")
    return out


def record_sim(out: str | Path, minutes: float, seed: int, profile_name: str | None = None,
               cfg: PredictorConfig | None = None, vehicle_path: str = "vehicle.yaml",
               sim_path: str = "sim.yaml") -> Path:
    from uav_agent.prediction.data import write_log

    cols = simulate_log(minutes, seed, profile_name, cfg, vehicle_path, sim_path)
    return write_log(out, cols, formats={"left_ticks": "%d", "right_ticks": "%d"})


def describe_log(cols: dict[str, np.ndarray]) -> str:
    t = cols["t"]
    return (f"{len(t)} rows, {t[-1] - t[0]:.0f} s; |a_x| p99 {np.percentile(np.abs(cols['a_x']), 99):.2f} m/s^2, "
            f"|omega_z| p99 {np.percentile(np.abs(cols['omega_z']), 99):.2f} rad/s, "
            f"v_x {np.min(cols['v_x']):.1f}..{np.max(cols['v_x']):.1f} m/s")

