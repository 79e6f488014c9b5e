"""A short synthetic session through the three loggers (UAV, UGV, simulator), with every panel fed.

Not the pipeline: closed-form motion (the UGV drives a curve in W, the UAV circles 2 m around
it at 3 m height, the gimbal points at it), a rendered image with four "tags" around the
projected target, made-up MPC / estimator numbers and mode changes. Used by the tests (in
process and as three subprocesses: ``python tests/telemetry/synthetic.py --node uav --rrd F``)
and to make the blueprint screenshot.
"""

from __future__ import annotations

import argparse
import math
import sys
import time

import numpy as np

from common.config import CameraConfig, GimbalConfig, UGVConfig
from common.rotations import R_C_B, quat_from_yaw, quat_mul, quat_to_rot, quat_from_axis_angle, rot_z
from common.telemetry import Telemetry, TelemetryConfig, add_cli_arguments, config_from_cli

RADIUS_M, HEIGHT_M, OMEGA_REF = 2.0, 3.0, 0.4
H, DT_MPC = 20, 0.1


def ugv_motion(t: float) -> tuple[float, float, float]:
    """v_x, a_x, omega_z of the UGV at t (s)."""
    return 1.0 + 0.5 * math.sin(0.3 * t), 0.15 * math.cos(0.3 * t), 0.2 * math.sin(0.2 * t)


def ugv_pose(t: float) -> tuple[np.ndarray, float]:
    """p_N_in_W, yaw (closed form of ugv_motion's integral, approximately)."""
    yaw = -math.cos(0.2 * t) + 1.0
    s = t - (0.5 / 0.3) * (math.cos(0.3 * t) - 1.0)
    return np.array([0.8 * s * math.cos(0.3 * yaw), 0.8 * s * math.sin(0.3 * yaw), 0.0]), 0.3 * yaw


def relative_state(t: float, cam: CameraConfig, gim: GimbalConfig) -> tuple[np.ndarray, bool]:
    """x (13,) in N with a gimbal that points at N's origin, and visibility."""
    phi = OMEGA_REF * t
    p = np.array([RADIUS_M * math.cos(phi), RADIUS_M * math.sin(phi), HEIGHT_M])
    yaw = phi + math.pi  # nose toward the UGV
    pitch = 0.08 * math.sin(1.3 * t)  # nose down positive (about +y_B)
    q = quat_mul(quat_from_yaw(yaw), quat_from_axis_angle(np.array([0.0, 1.0, 0.0]), pitch))
    theta = math.atan2(RADIUS_M, HEIGHT_M) - pitch + 0.05 * math.sin(0.7 * t)
    R_N_B = quat_to_rot(q)
    p_C = R_C_B(theta) @ (R_N_B.T @ (-p) - np.asarray(gim.p_C_in_B_m))
    x = np.zeros(13)
    x[0:3], x[3:6], x[6:10], x[12] = p, [0.0, 0.0, 0.0], q, theta
    if p_C[2] > 0.1:
        x[10], x[11] = cam.fx_px * p_C[0] / p_C[2], cam.fy_px * p_C[1] / p_C[2]
    else:
        x[10] = x[11] = math.nan
    visible = bool(p_C[2] > 0.1 and abs(x[10]) < cam.u_max_px and abs(x[11]) < cam.v_max_px)
    return x, visible


def render(cam: CameraConfig, uv: tuple[float, float] | None, t: float) -> tuple[np.ndarray, dict]:
    """A mono8 frame: a textured ground and four white tags around the target; their corners."""
    hgt, wid = cam.height_px, cam.width_px
    yy, xx = np.mgrid[0:hgt, 0:wid]
    img = (60 + 25 * np.sin(xx / 23.0 + t) * np.cos(yy / 31.0)).astype(np.uint8)
    corners = {}
    if uv is not None:
        cx, cy = wid / 2 + uv[0], hgt / 2 + uv[1]
        for k, (dx, dy) in enumerate(((-40, -40), (40, -40), (40, 40), (-40, 40))):
            x0, y0 = cx + dx - 15, cy + dy - 15
            c = np.array([[x0, y0], [x0 + 30, y0], [x0 + 30, y0 + 30], [x0, y0 + 30]])
            if np.all((c[:, 0] >= 0) & (c[:, 0] < wid) & (c[:, 1] >= 0) & (c[:, 1] < hgt)):
                img[int(y0):int(y0) + 30, int(x0):int(x0) + 30] = 235
                img[int(y0) + 8:int(y0) + 22, int(x0) + 8:int(x0) + 22] = 20
                corners[k] = c
    return img, corners


def _step_done(tele: Telemetry, pace: bool, rate_hz: float) -> None:
    """Real time: sleep a period. Otherwise let the logging thread catch up before the queue
    fills, so that nothing is dropped and the counts are exact."""
    if pace:
        time.sleep(1.0 / rate_hz)
    elif tele.enabled and tele.pending() > tele.cfg.queue_size // 4:
        tele.wait_idle()


def run_uav(tele: Telemetry, duration_s: float, rate_hz: float, t0: float, pace: bool) -> None:
    from uav_agent.telemetry import UAVTelemetry

    cam, gim = CameraConfig(), GimbalConfig()
    uav = UAVTelemetry(tele, cam, gim)
    ref = np.array([[RADIUS_M * math.cos(a), RADIUS_M * math.sin(a), HEIGHT_M] for a in np.linspace(0, 2 * math.pi, 73)])
    rng = np.random.default_rng(1)
    n = int(round(duration_s * rate_hz))
    for k in range(n):
        t = k / rate_hz
        s = t0 + t
        x, visible = relative_state(t, cam, gim)
        x_est = x.copy()
        x_est[0:3] += 0.05 * np.sin([t, 1.3 * t, 0.7 * t])
        x_est[10:12] += rng.normal(0.0, 2.0, 2)
        if k % max(1, int(rate_hz / 30)) == 0:
            img, corners = render(cam, (x[10], x[11]) if visible else None, t)
            uav.camera(s, img, corners, (x[10], x[11]) if visible else None)
        uav.estimate(s, x_est)
        uav.estimator_std(s, np.array([0.05, 0.05, 0.03]) * (1 + 0.3 * math.sin(t)), np.radians([1.0, 1.0, 2.0]))
        uav.reference(s, ref)
        plan = np.array([[RADIUS_M * math.cos(OMEGA_REF * (t + j * DT_MPC)), RADIUS_M * math.sin(OMEGA_REF * (t + j * DT_MPC)),
                          HEIGHT_M + 0.1 * math.sin(j / 3)] for j in range(H + 1)])
        uav.plan(s, plan)
        v_x, a_x, w = ugv_motion(t)
        fa = np.array([ugv_motion(t + j * DT_MPC)[1] for j in range(H)]) + 0.03
        fw = np.array([ugv_motion(t + j * DT_MPC)[2] for j in range(H)]) * 0.9
        uav.target_motion(s, v_x, a_x + rng.normal(0, 0.05), w + rng.normal(0, 0.01), fa, fw, DT_MPC)
        status = "solved" if k % 97 else "solved_inaccurate"
        ctrl = "fallback_shift" if k % 250 < 3 and k else "ok"  # a short run of QP failures now and then
        uav.mpc(s, 0.6 + 0.2 * rng.random() + (1.0 if k % 50 == 0 else 0.0), 8 + int(6 * rng.random()), status, ctrl,
                (-0.3 * (1.0 - math.exp(-t / 3.0)), 0.05 * math.sin(t), 0.0))  # drag-like, as offset-free sees it
        uav.link_ages(s, {"camera": 0.02 + 0.01 * rng.random(), "ugv_motion": 0.01 + 0.02 * rng.random(),
                          "attitude": 0.004})
        mode = "nominal"
        if 0.45 * duration_s < t < 0.6 * duration_s:
            mode = "degraded"
        elif t > 0.9 * duration_s:
            mode = "failsafe"
        uav.mode(s, mode, "camera frames late" if mode == "degraded" else ("lost the UGV link" if mode == "failsafe" else ""))
        _step_done(tele, pace, rate_hz)


def run_ugv(tele: Telemetry, duration_s: float, rate_hz: float, t0: float, pace: bool, robot_id: str = "ugv1") -> None:
    from ugv_agent.telemetry import UGVTelemetry

    ugv_cfg = UGVConfig()
    ugv = UGVTelemetry(tele, robot_id, ugv_cfg)
    per_m = ugv_cfg.encoder_ticks_per_rev / (2 * math.pi * ugv_cfg.wheel_radius_m)
    left = right = 0.0
    ugv.text(t0, "UGV agent started")
    for k in range(int(round(duration_s * rate_hz))):
        t = k / rate_hz
        v_x, a_x, w = ugv_motion(t)
        left += (v_x - w * ugv_cfg.track_width_m / 2) / rate_hz * per_m
        right += (v_x + w * ugv_cfg.track_width_m / 2) / rate_hz * per_m
        ugv.reading(t0 + t, int(left), int(right))
        ugv.estimate(t0 + t, v_x, a_x, w, valid=t > 0.5)
        _step_done(tele, pace, rate_hz)


def run_sim(tele: Telemetry, duration_s: float, rate_hz: float, t0: float, pace: bool) -> None:
    from sim.telemetry import SimTelemetry

    cam, gim = CameraConfig(), GimbalConfig()
    sim = SimTelemetry(tele)
    sim.text(t0, "simulator started")
    for k in range(int(round(duration_s * rate_hz))):
        t = k / rate_hz
        x, visible = relative_state(t, cam, gim)
        p_N, yaw = ugv_pose(t)
        p_B = p_N + rot_z(yaw) @ x[0:3]
        q_W_B = quat_mul(quat_from_yaw(yaw), x[6:10])
        sim.truth(t0 + t, p_B, q_W_B, p_N, yaw, x, visible)
        sim.ugv_motion(t0 + t, *ugv_motion(t))
        _step_done(tele, pace, rate_hz)


def run_all(tele: Telemetry, duration_s: float = 10.0, rate_hz: float = 50.0, t0: float = 0.0) -> None:
    run_sim(tele, duration_s, rate_hz, t0, False)
    run_ugv(tele, duration_s, rate_hz, t0, False)
    run_uav(tele, duration_s, rate_hz, t0, False)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description="log a synthetic session of one node (or all)")
    p.add_argument("--node", choices=("uav", "ugv", "sim", "all"), required=True)
    p.add_argument("--duration", type=float, default=4.0, help="s of session (default 4)")
    p.add_argument("--rate", type=float, default=50.0, help="Hz of the loop (default 50)")
    p.add_argument("--t0", type=float, default=0.0, help="first stamp (s)")
    p.add_argument("--pace", action="store_true", help="sleep one period per step (real time)")
    p.add_argument("--image-hz", type=float, help="camera image rate limit (Hz; default: the config's)")
    add_cli_arguments(p)
    args = p.parse_args(argv)
    try:
        base = TelemetryConfig(rates={"image_hz": args.image_hz}) if args.image_hz else TelemetryConfig()
        cfg = config_from_cli(args, base)
    except ValueError as err:
        print(f"synthetic: {err}", file=sys.stderr)
        return 2
    tele = Telemetry(cfg, node=args.node, strict=True)
    runner = {"uav": run_uav, "ugv": run_ugv, "sim": run_sim}
    if args.node == "all":
        run_all(tele, args.duration, args.rate, args.t0)
    else:
        runner[args.node](tele, args.duration, args.rate, args.t0, args.pace)
    tele.close()
    st = tele.stats()
    print(f"{args.node}: submitted {st.submitted} logged {st.logged} dropped {st.dropped_full} "
          f"errors {st.errors} rejected {st.rejected}")
    return 0 if st.errors == 0 and st.rejected == 0 else 1


if __name__ == "__main__":
    sys.exit(main())
