"""The summary's per-condition entries and ``report.md`` (ours beside the paper's figures)."""

from __future__ import annotations

from experiments.envelope import report_lines
from experiments.paper import GIMBAL_PAPER
from experiments.summary import fmt, provenance_line

ENTRY_FIELDS = (
    "condition", "predictor", "ugv_speed_m_s", "omega_ugv_rad_s", "r_ugv_m", "omega_rel_rad_s", "r_rel_m", "height_m",
    "required_accel_m_s2", "required_tilt_deg", "outcome", "exit_status", "duration_s", "settle_s", "peak_pitch_deg", "pitch_min_deg", "pitch_max_deg",
    "peak_pitch_all_deg", "gimbal_min_deg", "gimbal_max_deg", "gimbal_min_all_deg", "gimbal_max_all_deg",
    "gimbal_limit_deg", "gimbal_at_limit_fraction", "gimbal_reaches_limit", "vfov_exit_frames", "vfov_exit_episodes",
    "vfov_exit_time_s", "hfov_exit_frames", "invisible_frames", "visibility_rate", "rmse_m", "mean_image_distance_px",
    "median_image_distance_px", "max_accel_m_s2",
)


def entry(row: dict) -> dict:
    """A row's entry in ``summary.json``'s ``conditions`` (no series), with the paper's figures."""
    e = {k: row.get(k) for k in ENTRY_FIELDS}
    p = GIMBAL_PAPER.get(row["condition"], {})
    e.update({"paper_peak_pitch_deg": p.get("peak_pitch_deg"), "paper_gimbal_peak_deg": p.get("gimbal_peak_deg"),
              "paper_vfov_exits": p.get("vfov_exits")})
    return e


def report(summary: dict) -> str:
    cfg = summary["config"]
    lines = [
        "# Gimbal compensation under four motion conditions (the paper's real-world test, in simulation)",
        "",
        f"COPA, UGV on a circle (scripted: speed {cfg['ugv_speed_m_s']:g} m/s from t = 0, r_ugv = v / omega_ugv), UAV "
        f"on a relative circle at {cfg['height_m']:g} m, both counter-clockwise; {cfg['duration_s']:g} s per condition "
        f"(scenario `{cfg['scenario']}`); predictor(s) {', '.join(cfg['predictors'])}; UGV-motion messages: "
        f"{cfg['ugv_motion']}. Peak pitch and the gimbal range are taken after {cfg['settle_s']:g} s (the start from "
        "a level hover is not the orbit); FOV exits, visibility and RMSE over the whole run. Body pitch: ZYX-Euler "
        "pitch of the UAV's attitude in N (= in W); a vertical-FOV exit: the target out of view through the top or "
        "bottom edge (|v_I| > v_max with |u_I| in range). Paper: real UAV and UGV, outdoors.",
        "",
        "| condition | predictor | omega_ugv (rad/s) | r_ugv (m) | omega_rel (rad/s) | r_rel (m) | needed accel "
        "(m/s^2) / tilt (deg) | outcome | peak pitch (deg) | paper | gimbal min / max (deg) | at the limit | paper "
        "gimbal | vFOV exits (frames / episodes / s) | paper | visibility | RMSE (m) | mean px |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for e in summary["conditions"]:
        limit = f"{100 * e['gimbal_at_limit_fraction']:.1f} % of the time" if e["gimbal_reaches_limit"] else "never"
        vis = e["visibility_rate"]
        lines.append(
            f"| ({e['condition']}) | {e['predictor']} | {e['omega_ugv_rad_s']:g} | {fmt(e['r_ugv_m'])} | "
            f"{e['omega_rel_rad_s']:g} | {e['r_rel_m']:g} | {fmt(e['required_accel_m_s2'], '.1f')} / "
            f"{fmt(e['required_tilt_deg'], '.0f')} | {e['outcome']} | {fmt(e['peak_pitch_deg'], '.1f')} | "
            f"{fmt(e['paper_peak_pitch_deg'], '.0f')} | {fmt(e['gimbal_min_deg'], '.1f')} / "
            f"{fmt(e['gimbal_max_deg'], '.1f')} | {limit} (±{e['gimbal_limit_deg']:g}) | "
            f"{'±' + fmt(e['paper_gimbal_peak_deg'], '.0f') if e['paper_gimbal_peak_deg'] is not None else '---'} | "
            f"{e['vfov_exit_frames']} / {e['vfov_exit_episodes']} / {fmt(e['vfov_exit_time_s'], '.2f')} | "
            f"{e['paper_vfov_exits']} | {fmt(None if vis is None else 100 * vis, '.2f')} % | {fmt(e['rmse_m'])} | "
            f"{fmt(e['mean_image_distance_px'], '.1f')} |")
    lines += [
        "",
        "Paper: (c) 43 deg body pitch and an 83 deg gimbal angle, (d) 33 deg and 83 deg; no vertical-FOV exit in the "
        "four conditions; (a) and (b) without figures. The paper gives neither r_ugv (here v / omega_ugv) nor the "
        "height nor the senses of rotation. 'Needed': perfect tracking's peak horizontal acceleration in the steady "
        "orbit, r_rel (omega_ugv + omega_rel)^2 + v omega_ugv, and the tilt atan(a / g) it takes; above 3 m/s^2 the "
        "condition itself leaves the simulation's envelope (see below).",
        "",
    ]
    if summary.get("envelope"):
        lines += report_lines(summary["envelope"], {p: f"COPA, {p.upper()}" for p in summary["envelope"]["methods"]})
    lines += [provenance_line(summary.get("provenance")), "",
              "Figure: `gimbal_conditions.png` (per condition: relative trajectory in N, u_I and v_I, body pitch and "
              "gimbal angle over time).", ""]
    return "\n".join(lines)
