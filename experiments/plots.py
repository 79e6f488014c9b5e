"""Figures of the experiments (matplotlib, Agg). Each function writes one PNG and returns its path."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from experiments.paper import METHOD_LABELS  # noqa: E402

COLORS = {"copa": "#d62728", "coni": "#1f77b4", "coni-poi": "#2ca02c", "coni-pid": "#9467bd"}


def _label(m: str) -> str:
    return METHOD_LABELS.get(m, m)


def image_scatter(uv_by_method: dict[str, np.ndarray], u_max_px: float, v_max_px: float, path: Path) -> Path:
    """Target image coordinates (u_I, v_I) per frame, FOV rectangle, per-method median-distance circle."""
    methods = list(uv_by_method)
    fig, axes = plt.subplots(1, len(methods), figsize=(4.2 * len(methods), 3.8), squeeze=False)
    for ax, m in zip(axes[0], methods):
        uv = np.asarray(uv_by_method[m]).reshape(-1, 2)
        if uv.size:
            ax.scatter(uv[:, 0], uv[:, 1], s=1, alpha=0.08, color=COLORS.get(m, "k"), rasterized=True)
            med = float(np.median(np.hypot(uv[:, 0], uv[:, 1])))
            ax.add_patch(plt.Circle((0, 0), med, fill=False, color="k", lw=1.2))
            ax.set_title(f"{_label(m)}  (median {med:.0f} px)")
        else:
            ax.set_title(f"{_label(m)}  (no visible frames)")
        ax.add_patch(plt.Rectangle((-u_max_px, -v_max_px), 2 * u_max_px, 2 * v_max_px, fill=False, ls="--", color="gray"))
        ax.set_xlim(-1.15 * u_max_px, 1.15 * u_max_px)
        ax.set_ylim(1.15 * v_max_px, -1.15 * v_max_px)  # image y down
        ax.set_aspect("equal")
        ax.set_xlabel("u_I (px)")
    axes[0][0].set_ylabel("v_I (px)")
    fig.tight_layout()
    fig.savefig(path, dpi=130)
    plt.close(fig)
    return path


def rmse_distribution(rows: list[dict], methods: list[str], path: Path) -> Path:
    """Per-method RMSE (violin + points), Out-of-Range trials excluded; lines pair the same trial."""
    fig, ax = plt.subplots(figsize=(1.8 * len(methods) + 2, 4))
    by = {(r["method"], r["trial"]): r for r in rows}
    trials = sorted({r["trial"] for r in rows})
    xs = {m: i for i, m in enumerate(methods)}
    for j in trials:
        pts = [(xs[m], by[(m, j)]["rmse_m"]) for m in methods if (m, j) in by and by[(m, j)]["outcome"] != "out_of_range"]
        if len(pts) > 1:
            ax.plot(*zip(*pts), color="gray", lw=0.5, ls=":", alpha=0.6)
    for m in methods:
        vals = [by[(m, j)]["rmse_m"] for j in trials if (m, j) in by and by[(m, j)]["outcome"] != "out_of_range"]
        if len(vals) > 1:
            parts = ax.violinplot([vals], positions=[xs[m]], widths=0.7, showextrema=False)
            for b in parts["bodies"]:
                b.set_facecolor(COLORS.get(m, "k"))
                b.set_alpha(0.3)
        if vals:
            jitter = np.random.default_rng(0).uniform(-0.08, 0.08, len(vals))
            ax.scatter(xs[m] + jitter, vals, s=10, color=COLORS.get(m, "k"), zorder=3)
    ax.set_xticks(range(len(methods)), [_label(m) for m in methods])
    ax.set_ylabel("tracking RMSE (m)")
    ax.set_title("RMSE per trial (Out-of-Range excluded; dotted: same trial)")
    fig.tight_layout()
    fig.savefig(path, dpi=130)
    plt.close(fig)
    return path


def outcome_bars(summary: dict, methods: list[str], path: Path) -> Path:
    """Stacked counts of success / Out-of-FOV / Out-of-Range per method."""
    fig, ax = plt.subplots(figsize=(1.6 * len(methods) + 2, 3.6))
    s = np.array([summary[m]["successes"] for m in methods])
    f = np.array([summary[m]["out_of_fov"] for m in methods])
    r = np.array([summary[m]["out_of_range"] for m in methods])
    x = np.arange(len(methods))
    ax.bar(x, s, color="#4caf50", label="success")
    ax.bar(x, f, bottom=s, color="#ffb300", label="Out-of-FOV")
    ax.bar(x, r, bottom=s + f, color="#e53935", label="Out-of-Range")
    for i in range(len(methods)):
        ax.text(x[i], s[i] + f[i] + r[i] + 0.3, f"{s[i]}/{s[i] + f[i] + r[i]}", ha="center")
    ax.set_xticks(x, [_label(m) for m in methods])
    ax.set_ylabel("trials")
    ax.legend(loc="upper right", fontsize=8)
    ax.set_title("Trial outcomes")
    fig.tight_layout()
    fig.savefig(path, dpi=130)
    plt.close(fig)
    return path


def trial_overview(series: dict, u_max_px: float, v_max_px: float, path: Path, title: str = "") -> Path:
    """One trial: relative trajectory in N vs reference, image coordinates, gimbal angle, error."""
    t = series["t"]
    p, pr = series["p_B_in_N"], series["p_ref"]
    fig, ax = plt.subplots(2, 2, figsize=(11, 7.5))
    ax[0, 0].plot(pr[:, 0], pr[:, 1], "k--", lw=1, label="reference")
    ax[0, 0].plot(p[:, 0], p[:, 1], color=COLORS["copa"], lw=1, label="UAV in N")
    ax[0, 0].plot(0, 0, "ks", label="UGV (N origin)")
    ax[0, 0].set_aspect("equal")
    ax[0, 0].set_xlabel("x_N (m)")
    ax[0, 0].set_ylabel("y_N (m)")
    ax[0, 0].legend(fontsize=8, loc="lower left", framealpha=0.6)
    ax[0, 0].set_title("relative trajectory")
    vis = series["visible"].astype(bool)
    ax[0, 1].scatter(series["u_I"][vis], series["v_I"][vis], s=2, c=t[vis], cmap="viridis")
    ax[0, 1].add_patch(plt.Rectangle((-u_max_px, -v_max_px), 2 * u_max_px, 2 * v_max_px, fill=False, ls="--", color="gray"))
    ax[0, 1].set_xlim(-1.1 * u_max_px, 1.1 * u_max_px)
    ax[0, 1].set_ylim(1.1 * v_max_px, -1.1 * v_max_px)
    ax[0, 1].set_aspect("equal")
    ax[0, 1].set_title("target on the image plane (colour: time)")
    ax[1, 0].plot(t, np.degrees(series["gimbal_angle"]), label="gimbal angle")
    ax[1, 0].set_ylabel("deg")
    ax[1, 0].set_xlabel("t (s)")
    ax[1, 0].legend(fontsize=8)
    err = np.linalg.norm(p - pr, axis=1)
    ax[1, 1].plot(t, err, label="|p - p_ref|")
    ax[1, 1].plot(t, np.hypot(series["u_I"], series["v_I"]) / 320.0, alpha=0.6, label="image distance / 320 px")
    ax[1, 1].set_xlabel("t (s)")
    ax[1, 1].legend(fontsize=8)
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path
