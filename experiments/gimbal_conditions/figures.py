"""``gimbal_conditions.png``: one column per condition, as the paper's Fig. realworld_exp1 (less its
aerial photographs): the relative trajectory of B in N against the reference circle, the target's
image coordinates u_I and v_I with the image edges, and the body pitch (left axis) with the gimbal
angle (right axis, the servo's limits dashed) over time. One line style per predictor."""

from __future__ import annotations

from pathlib import Path

import numpy as np

STYLES = {"zoh": "-", "tcn": "--"}


def conditions_figure(rows: list[dict], conditions: list[str], predictors: list[str], u_max_px: float,
                      v_max_px: float, path: Path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    by = {(r["predictor"], r["condition"]): r for r in rows}
    n = len(conditions)
    fig, axes = plt.subplots(3, n, figsize=(4.3 * n, 10.0), squeeze=False, constrained_layout=True)
    for k, c in enumerate(conditions):
        ax_xy, ax_uv, ax_pg = axes[0][k], axes[1][k], axes[2][k]
        ax_th = ax_pg.twinx()
        first = next((by[(p, c)] for p in predictors if (p, c) in by), None)
        if first is None:
            continue
        title = (f"({c}) $\\omega_{{ugv}}$ {first['omega_ugv_rad_s']:g} rad/s, $r_{{ugv}}$ {first['r_ugv_m']:.2f} m\n"
                 f"$\\omega_{{rel}}$ {first['omega_rel_rad_s']:g} rad/s, $r_{{rel}}$ {first['r_rel_m']:g} m")
        ax_xy.set_title(title, fontsize=9)
        s0 = first["series"]
        ax_xy.plot(s0["ref_N"][:, 0], s0["ref_N"][:, 1], "k--", lw=1.0, label="reference")
        for p in predictors:
            r = by.get((p, c))
            if r is None:
                continue
            s, ls = r["series"], STYLES.get(p, ":")
            t = s["t"]
            ax_xy.plot(s["flown_N"][:, 0], s["flown_N"][:, 1], color="tab:red", ls=ls, lw=0.9, label=f"UAV in N ({p})")
            ax_uv.plot(t, s["u_I"], color="tab:blue", ls=ls, lw=0.8, label=f"$u_I$ ({p})")
            ax_uv.plot(t, s["v_I"], color="tab:orange", ls=ls, lw=0.8, label=f"$v_I$ ({p})")
            ax_pg.plot(t, np.degrees(s["pitch"]), color="tab:green", ls=ls, lw=0.9, label=f"body pitch ({p})")
            ax_th.plot(t, np.degrees(s["gimbal_angle"]), color="tab:purple", ls=ls, lw=0.9, label=f"gimbal θ ({p})")
        lim = first["gimbal_limit_deg"]
        for y in (-lim, lim):
            ax_th.axhline(y, color="tab:purple", lw=0.6, ls=":")
        for y in (-v_max_px, v_max_px):
            ax_uv.axhline(y, color="tab:orange", lw=0.6, ls=":")
        for y in (-u_max_px, u_max_px):
            ax_uv.axhline(y, color="tab:blue", lw=0.6, ls=":")
        ax_xy.plot(0.0, 0.0, "ks", ms=5)
        ax_xy.set_aspect("equal", adjustable="datalim")
        ax_xy.set_xlabel("x_N (m)")
        ax_xy.set_ylabel("y_N (m)")
        ax_xy.grid(alpha=0.3)
        ax_uv.set_xlabel("t (s)")
        ax_uv.set_ylabel("image coordinates (px)")
        ax_uv.set_ylim(-1.15 * max(u_max_px, v_max_px), 1.15 * max(u_max_px, v_max_px))
        ax_uv.grid(alpha=0.3)
        ax_pg.set_xlabel("t (s)")
        ax_pg.set_ylabel("body pitch (deg)", color="tab:green")
        ax_th.set_ylabel("gimbal angle θ (deg)", color="tab:purple")
        ax_th.set_ylim(-1.1 * lim, 1.1 * lim)
        ax_pg.set_ylim(-1.1 * lim, 1.1 * lim)  # the same scale: compensation reads as a mirror image
        ax_pg.grid(alpha=0.3)
        if k == 0:
            ax_xy.legend(fontsize=7, loc="lower left", framealpha=0.6)
            ax_uv.legend(fontsize=7, loc="lower left", framealpha=0.6, ncol=2)
            h1, l1 = ax_pg.get_legend_handles_labels()
            h2, l2 = ax_th.get_legend_handles_labels()
            ax_pg.legend(h1 + h2, l1 + l2, fontsize=7, loc="lower left", framealpha=0.6)
    fig.suptitle("Gimbal compensation under four motion conditions (COPA; paper Fig. realworld_exp1)", fontsize=11)
    fig.savefig(path, dpi=130)
    plt.close(fig)
    return path
