"""The paper's combined normalized prediction error E_c(h) (``copa predictor eval`` computes it here;
its report and figure are ``experiments.predictor_eval``).

For lead time h (0.1 .. 2.0 s) over the N_s prediction times i of held-out logs:

    E_c(h) = sqrt( 1/N_s sum_i [ ((a_hat_i(h) - a_i(h)) / sigma_a)^2 + ((w_hat_i(h) - w_i(h)) / sigma_w)^2 ] )

Ground truth a_i(h), w_i(h): the zero-phase low-passed log signals (the training targets; on a
real UGV nothing better exists); sigma_a, sigma_w: their standard deviations over the evaluation
data. TCN: the deployed path (buffer of the log's estimator output, network, inverse transform,
clipping) at every frame with a full window and a full 2 s future; ZOH: the latest frame held.
Both see the same inputs.

Held-command reference (simulated logs only, i.e. with the ``v_x_true, omega_z_true, speed_cmd,
yaw_rate_cmd`` columns of ``record-sim``): the UGV's own response model (``common.ugv_model``) run
from the true (v_x, omega_z) at each prediction time with the command then in force held over the
horizon. It knows what no predictor on the robot knows (the truth and the current command) but not
the future command switches, so it shows how much of E_c is predictable from the motion itself;
reported as ``held_command`` (E_c and reduction vs ZOH), not a target.

95 % confidence intervals: paired circular moving-block bootstrap over prediction times
(``eval.block_s`` blocks, ``eval.bootstrap_samples`` resamples, the same resample for TCN and
ZOH), percentile intervals; also for ``reduction_at_2s`` = 1 - E_c,TCN(2 s) / E_c,ZOH(2 s).
"""

from __future__ import annotations

import math

import numpy as np

from common.config import UGVConfig
from common.ugv_model import speed_yaw_rate_step
from uav_agent.prediction.config import PredictorConfig, WindowConfig
from uav_agent.prediction.data import make_windows, read_log

REFERENCE_COLUMNS = ("v_x_true", "omega_z_true", "speed_cmd", "yaw_rate_cmd")


def squared_normalized_errors(pred: np.ndarray, truth: np.ndarray, sigma: np.ndarray) -> np.ndarray:
    """(n, H) sum over the two channels of ((pred - truth) / sigma)^2; pred, truth (n, H, 2)."""
    return (((pred - truth) / np.asarray(sigma)) ** 2).sum(axis=2)


def ec_from_errors(e: np.ndarray) -> np.ndarray:
    """E_c(h) (H,) from squared normalized errors (n, H)."""
    return np.sqrt(e.mean(axis=0))


def block_bootstrap(e_a: np.ndarray, e_b: np.ndarray, block: int, n_boot: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Paired circular moving-block bootstrap of E_c: (n_boot, H) for each of e_a, e_b (n, H)."""
    n = e_a.shape[0]
    block = int(max(1, min(block, n)))
    n_blocks = int(math.ceil(n / block))

    def block_sums(e):
        ext = np.concatenate([e, e[: block - 1]], axis=0)
        c = np.concatenate([np.zeros((1, e.shape[1])), np.cumsum(ext, axis=0)], axis=0)
        return c[block:] - c[:-block]  # (n, H): sum of the circular block starting at i

    sa, sb = block_sums(e_a), block_sums(e_b)
    rng = np.random.default_rng(seed)
    starts = rng.integers(0, n, size=(n_boot, n_blocks))
    count = n_blocks * block
    ba = np.sqrt(sa[starts].sum(axis=1) / count)
    bb = np.sqrt(sb[starts].sum(axis=1) / count)
    return ba, bb


def held_command_forecast(ugv: UGVConfig, v_x: np.ndarray, omega_z: np.ndarray, speed_cmd: np.ndarray,
                          yaw_rate_cmd: np.ndarray, window: WindowConfig, dt_s: float) -> np.ndarray:
    """(n, H, 2) [a_x, omega_z] at lead times k * output_dt_s, k = 1..H, from the states (n,) (m/s,
    rad/s) with the commands (n,) held; a_x is the mean over the frame period ending at each lead
    time (as a 50 Hz reading sees it). ``dt_s`` must divide the frame period."""
    per_frame = int(round(window.frame_dt_s / dt_s))
    if per_frame < 1 or abs(per_frame * dt_s - window.frame_dt_s) > 1e-9:
        raise ValueError(f"reference_dt_s {dt_s} must divide the frame period {window.frame_dt_s}")
    per_out = per_frame * window.output_stride_frames
    v, w = np.asarray(v_x, dtype=float).copy(), np.asarray(omega_z, dtype=float).copy()
    out = np.zeros((v.shape[0], window.output_steps, 2))
    v_hist = [v]
    for step in range(1, window.output_steps * per_out + 1):
        v, w = speed_yaw_rate_step(ugv, v, w, speed_cmd, yaw_rate_cmd, dt_s)
        v_hist.append(v)
        if step % per_out == 0:
            k = step // per_out - 1
            out[:, k, 0] = (v - v_hist[step - per_frame]) / window.frame_dt_s
            out[:, k, 1] = w
    return out


def evaluate_logs(log_paths, model_path=None, cfg: PredictorConfig | None = None, bootstrap: int | None = None,
                  ugv: UGVConfig | None = None) -> dict:
    """The summary dict of ``run_eval`` (no files written). ``ugv``: the UGV model of the
    held-command reference (default configs/vehicle.yaml's)."""
    from uav_agent.prediction.tcn import DEFAULT_MODEL_PATH, LoadedModel

    cfg = cfg or PredictorConfig()
    model = LoadedModel(model_path or DEFAULT_MODEL_PATH, backend="numpy")
    mcfg = model.cfg  # window and preprocessing as trained
    mcfg = mcfg.model_copy(update={"log": cfg.log})
    xs, ys, refs = [], [], []
    n_frames = 0
    for p in log_paths:
        log = read_log(p, cfg.log, mcfg.window)
        w = make_windows(log, mcfg)
        if len(w) == 0:
            raise ValueError(f"{p}: too short for one window with a 2 s future")
        xs.append(w.x)
        ys.append(w.y)
        n_frames += log.frames
        if all(c in seg for seg in log.segments for c in REFERENCE_COLUMNS):
            refs.append(_reference_for(log, w, mcfg.window, cfg.eval.reference_dt_s, ugv))
        else:
            refs.append(None)
    x, y = np.concatenate(xs), np.concatenate(ys)
    # sigma of the ground truth over the evaluation data: the filtered signals at the target times
    sigma = y.reshape(-1, y.shape[2]).std(axis=0)
    y_tcn = model.predict(x)
    y_zoh = np.repeat(x[:, -1:, :], y.shape[1], axis=1)
    e_tcn = squared_normalized_errors(y_tcn, y, sigma)
    e_zoh = squared_normalized_errors(y_zoh, y, sigma)
    ec_tcn, ec_zoh = ec_from_errors(e_tcn), ec_from_errors(e_zoh)
    ev = cfg.eval
    n_boot = int(bootstrap or ev.bootstrap_samples)
    block = int(round(ev.block_s * mcfg.window.frame_rate_hz))
    bt, bz = block_bootstrap(e_tcn, e_zoh, block, n_boot, ev.seed)
    a = (1.0 - ev.confidence) / 2.0
    q = [100 * a, 100 * (1 - a)]
    ci_t = np.percentile(bt, q, axis=0).T
    ci_z = np.percentile(bz, q, axis=0).T
    red_boot = 1.0 - bt[:, -1] / bz[:, -1]
    per_channel = {}
    for ci, name in enumerate(("a_x", "omega_z")):
        per_channel[name] = {
            "tcn_rmse": np.sqrt(((y_tcn[:, :, ci] - y[:, :, ci]) ** 2).mean(axis=0)).tolist(),
            "zoh_rmse": np.sqrt(((y_zoh[:, :, ci] - y[:, :, ci]) ** 2).mean(axis=0)).tolist(),
        }
    held = None
    if refs and all(r is not None for r in refs):
        ec_ref = ec_from_errors(squared_normalized_errors(np.concatenate(refs), y, sigma))
        held = {"ec": ec_ref.tolist(), "reduction_at_2s": float(1.0 - ec_ref[-1] / ec_zoh[-1]),
                "reduction": (1.0 - ec_ref / ec_zoh).tolist()}
    return {
        "horizons_s": list(mcfg.window.horizons_s),
        "held_command": held,
        "tcn": ec_tcn.tolist(),
        "zoh": ec_zoh.tolist(),
        "tcn_ci95": ci_t.tolist(),
        "zoh_ci95": ci_z.tolist(),
        "reduction_at_2s": float(1.0 - ec_tcn[-1] / ec_zoh[-1]),
        "reduction_at_2s_ci95": np.percentile(red_boot, q).tolist(),
        "reduction": (1.0 - ec_tcn / ec_zoh).tolist(),
        "sigma": {"a_x": float(sigma[0]), "omega_z": float(sigma[1])},
        "per_channel_rmse": per_channel,
        "n_samples": int(x.shape[0]),
        "frames": int(n_frames),
        "logs": [str(p) for p in log_paths],
        "model": model.path,
        "bootstrap": {"samples": n_boot, "block_s": ev.block_s, "confidence": ev.confidence, "seed": ev.seed},
    }


def _reference_for(log, w, window: WindowConfig, dt_s: float, ugv: UGVConfig | None) -> np.ndarray:
    """The held-command forecast at each window's latest frame (its segment's truth and command)."""
    if ugv is None:
        from common.config import load_vehicle

        ugv = load_vehicle().ugv
    cols = {c: np.zeros(len(w)) for c in REFERENCE_COLUMNS}
    for si, seg in enumerate(log.segments):
        m = w.segment == si
        if not m.any():
            continue
        i = np.clip(np.searchsorted(seg["t"], w.t_s[m] - 1e-9), 0, len(seg["t"]) - 1)
        for c in REFERENCE_COLUMNS:
            cols[c][m] = seg[c][i]
    return held_command_forecast(ugv, cols["v_x_true"], cols["omega_z_true"], cols["speed_cmd"],
                                 cols["yaw_rate_cmd"], window, dt_s)
