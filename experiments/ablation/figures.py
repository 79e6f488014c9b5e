"""``ablation_panels.png``: the paper's ablation panels (a)-(d) from the rows and paired events."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from experiments.ablation.stats import EXCEEDANCE_THRESHOLDS_M

DV_BINS_M_S = (0.0, 2.0, 4.0, 6.0, 10.0)
DW_BINS_RAD_S = (0.0, 0.5, 1.0, 2.0)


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
