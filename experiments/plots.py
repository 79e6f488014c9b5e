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


FAILED_OUTCOMES = ("out_of_range", "failed")


def failed_pairs(rows: list[dict], methods: list[str], reference: str = "copa") -> list[tuple[str, int]]:
    """(baseline, trial) of the trials where a baseline failed (Out-of-Range or crashed / non-finite /
    controller error) and ``reference`` succeeded, sorted: the pairs the paper's raincloud joins."""
    by = {(r["method"], r["trial"]): r for r in rows}
    out = []
    for m in methods:
        if m == reference:
            continue
        for (mm, j), r in by.items():
            ref = by.get((reference, j))
            if mm == m and ref is not None and r["outcome"] in FAILED_OUTCOMES and ref["outcome"] == "success":
                out.append((m, j))
    return sorted(out, key=lambda p: (methods.index(p[0]), p[1]))


def rmse_distribution(rows: list[dict], methods: list[str], path: Path, reference: str = "copa") -> Path:
    """Raincloud of the per-trial RMSE per method (violin + points; Out-of-Range trials excluded, as
    the summary's RMSE). Gray dotted lines join, as the paper's figure, only the trials where a
    baseline failed (``failed_pairs``) and ``reference`` succeeded; the baseline's end of such a line
    is a hollow marker at the RMSE of the part it flew."""
    fig, ax = plt.subplots(figsize=(1.8 * len(methods) + 2, 4))
    by = {(r["method"], r["trial"]): r for r in rows}
    trials = sorted({r["trial"] for r in rows})
    xs = {m: i for i, m in enumerate(methods)}
    rng = np.random.default_rng(0)
    jitter = {}
    for m in methods:
        ok = [j for j in trials if (m, j) in by and by[(m, j)]["outcome"] != "out_of_range"]
        vals = [by[(m, j)]["rmse_m"] for j in ok]
        if len(vals) > 1:
            parts = ax.violinplot([vals], positions=[xs[m]], widths=0.7, showextrema=False)
            for b in parts["bodies"]:
                b.set_facecolor(COLORS.get(m, "k"))
                b.set_alpha(0.3)
        jit = rng.uniform(-0.08, 0.08, len(ok))
        jitter.update({(m, j): x for j, x in zip(ok, jit)})
        if vals:
            ax.scatter(xs[m] + jit, vals, s=10, color=COLORS.get(m, "k"), zorder=3)
    pairs = failed_pairs(rows, methods, reference) if reference in xs else []
    for m, j in pairs:
        b, c = by[(m, j)], by[(reference, j)]
        xb, xc = xs[m] + jitter.get((m, j), 0.0), xs[reference] + jitter.get((reference, j), 0.0)
        ax.plot([xb, xc], [b["rmse_m"], c["rmse_m"]], color="gray", lw=0.8, ls=":", zorder=2)
        ax.scatter([xb], [b["rmse_m"]], s=22, facecolors="none", edgecolors=COLORS.get(m, "k"), zorder=4)
    ax.set_xticks(range(len(methods)), [_label(m) for m in methods])
    ax.set_ylabel("tracking RMSE (m)")
    ax.set_title(f"RMSE per trial (Out-of-Range excluded)\ndotted: the {len(pairs)} trials a baseline failed and "
                 f"{_label(reference)} succeeded (hollow: RMSE until it failed)", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=130)
    plt.close(fig)
    return path


def outcome_bars(summary: dict, methods: list[str], path: Path) -> Path:
    """Stacked counts of success / Out-of-FOV / Out-of-Range / failed (crash, non-finite state,
    controller error) per method."""
    fig, ax = plt.subplots(figsize=(1.6 * len(methods) + 3.2, 3.6))
    x = np.arange(len(methods))
    bottom = np.zeros(len(methods), dtype=int)
    for key, color, label in (("successes", "#4caf50", "success"), ("out_of_fov", "#ffb300", "Out-of-FOV"),
                              ("out_of_range", "#e53935", "Out-of-Range"), ("failed", "#424242", "failed (crash)")):
        n = np.array([summary[m].get(key, 0) for m in methods], dtype=int)
        ax.bar(x, n, bottom=bottom, color=color, label=label)
        bottom = bottom + n
    top = float(max(bottom.max(initial=0), 1)) * 1.15
    ax.set_ylim(0.0, top)
    for i, m in enumerate(methods):
        ax.text(x[i], bottom[i] + 0.02 * top, f"{summary[m]['successes']}/{bottom[i]}", ha="center", va="bottom")
    ax.set_xticks(x, [_label(m) for m in methods])
    ax.set_ylabel("trials")
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8)
    ax.set_title("Trial outcomes")
    fig.tight_layout()
    fig.savefig(path, dpi=130)
    plt.close(fig)
    return path


def figure8_paths(rows: list[dict], methods: list[str], shapes, scales, path: Path) -> Path:
    """The paper's figure-8 trajectory figure: per cell (shape x scale) the reference relative path
    (dashed) and each method's flown path, x-y of B in N (rows' ``path``, ``experiments.trial.
    decimated_path``); a path that ends early (Out-of-Range, crash) ends in a cross."""
    from common.reference import FIGURE8_SCALES_M

    fig, axes = plt.subplots(len(shapes), len(scales), figsize=(4.2 * len(scales), 3.9 * len(shapes)), squeeze=False)
    by = {(r["tag"], r["method"]): r for r in rows}
    for i, shape in enumerate(shapes):
        for k, scale in enumerate(scales):
            ax = axes[i][k]
            tag = f"{shape}/{scale}"
            ref_drawn = False
            for m in methods:
                p = (by.get((tag, m)) or {}).get("path")
                if not p:
                    continue
                if not ref_drawn:
                    ax.plot(p["ref_N"][:, 0], p["ref_N"][:, 1], "k--", lw=1.0, label="reference")
                    ref_drawn = True
                f = p["flown_N"]
                ax.plot(f[:, 0], f[:, 1], color=COLORS.get(m, "k"), lw=0.9, alpha=0.85, label=_label(m))
                if by[(tag, m)]["outcome"] in FAILED_OUTCOMES and len(f):
                    ax.plot(f[-1, 0], f[-1, 1], "x", color=COLORS.get(m, "k"), ms=8, mew=2)
            ax.plot(0.0, 0.0, "ks", ms=5)
            ax.set_aspect("equal", adjustable="datalim")
            ax.set_title(f"{shape} figure-8, {scale} (A = {FIGURE8_SCALES_M.get(scale, float('nan')):g} m)", fontsize=9)
            ax.set_xlabel("x_N (m)")
            ax.set_ylabel("y_N (m)")
            ax.grid(alpha=0.3)
    axes[0][0].legend(fontsize=7, loc="best", framealpha=0.7)
    fig.suptitle("Relative trajectories of B in N: reference (dashed) and flown; square: the UGV, cross: Out-of-Range "
                 "or crash", fontsize=10)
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
