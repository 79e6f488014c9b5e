"""``render_ms``: the renderer's time per 640x480 frame on one core over a realistic flight.

``pose_sequence(n, seed)`` is a 30 Hz capture sequence of a UAV following a UGV that drives a
curve at 3 m/s: the camera 1 m to 5 m from the UGV (the range swinging with a 7 s period), 25
to 75 deg below the horizon, circling it, with pointing errors up to ~10 deg and image roll up
to ~15 deg (a tilted UAV), and the velocities that make the motion blur.
``bench_render(n)`` renders it (defaults: ``configs/sim.yaml``'s render section, the simulated
camera of ``configs/vehicle.yaml`` with zero distortion, the synthetic tag layout), pinned to one
core, and returns {"p50": ms, "p99": ms, "n": n, "mean": ms, "cpu_p50": ms, "cpu_p99": ms} (wall
time; cpu_* the thread's CPU time, which a machine shared with other work inflates less).

``python -m sim.render.bench --frames 600 [--save DIR]`` prints the JSON (and writes every 60th
frame as PNG into DIR); ``--examples DIR`` writes ``example_frames()`` (``docs/render/``).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

import cv2
import numpy as np

from common.config import CameraConfig, load_vehicle
from common.rotations import quat_from_axis_angle, quat_to_rot
from sim.config import RenderConfig, load_sim_config
from sim.render.renderer import CameraRenderer
from sim.render.textures import synthetic_bundle
from sim.render.world import RenderWorld


def look_at(p_C_in_W: np.ndarray, target_in_W: np.ndarray) -> np.ndarray:
    """R_W_C of a camera at p_C looking at target with the image's x axis horizontal
    (OpenCV camera: z along the line of sight, y down)."""
    z = np.asarray(target_in_W, float) - np.asarray(p_C_in_W, float)
    z /= np.linalg.norm(z)
    x = np.cross(z, [0.0, 0.0, 1.0])
    if np.linalg.norm(x) < 1e-9:  # looking straight down or up: any horizontal x
        x = np.array([0.0, -1.0, 0.0])
    x /= np.linalg.norm(x)
    return np.stack([x, np.cross(z, x), z], axis=1)


def default_calibration(camera: CameraConfig | None = None) -> tuple[np.ndarray, np.ndarray, tuple[int, int]]:
    """K, dist (zeros) and size of the ideal pinhole of ``CameraConfig`` (principal point at the
    image centre, (W - 1) / 2, (H - 1) / 2)."""
    cam = camera or load_vehicle().camera
    K = np.array([[cam.fx_px, 0.0, (cam.width_px - 1) / 2.0], [0.0, cam.fy_px, (cam.height_px - 1) / 2.0], [0, 0, 1.0]])
    return K, np.zeros(5), (cam.width_px, cam.height_px)


def pose_sequence(n: int, seed: int = 0, rate_hz: float = 30.0) -> list[RenderWorld]:
    """n captures at rate_hz of the flight described in the module docstring."""
    rng = np.random.default_rng(seed)
    ph = rng.uniform(0, 2 * math.pi, 6)
    dt = 1.0 / rate_hz
    t = np.arange(n + 1) * dt
    speed, yaw_rate = 3.0, 0.15 * np.sin(2 * math.pi * t / 11.0 + ph[0])
    yaw = np.concatenate([[0.0], np.cumsum(yaw_rate[:-1] * dt)])
    pN = np.zeros((n + 1, 3))
    pN[1:, 0] = np.cumsum(speed * np.cos(yaw[:-1]) * dt)
    pN[1:, 1] = np.cumsum(speed * np.sin(yaw[:-1]) * dt)
    rng_m = 3.0 + 2.0 * np.sin(2 * math.pi * t / 7.0 + ph[1])
    el = np.radians(50.0 + 25.0 * np.sin(2 * math.pi * t / 5.3 + ph[2]))
    az = 0.4 * t + ph[3]
    pC = pN + np.stack([rng_m * np.cos(el) * np.cos(az), rng_m * np.cos(el) * np.sin(az), rng_m * np.sin(el)], 1)
    err_yaw = np.radians(8.0) * np.sin(2 * math.pi * t / 3.1 + ph[4])
    err_pitch = np.radians(8.0) * np.sin(2 * math.pi * t / 2.3 + ph[5])
    roll = np.radians(15.0) * np.sin(2 * math.pi * t / 4.1)
    R = []
    for k in range(n + 1):
        R0 = look_at(pC[k], pN[k])
        E = quat_to_rot(quat_from_axis_angle([0, 1, 0], err_yaw[k])) @ quat_to_rot(
            quat_from_axis_angle([1, 0, 0], err_pitch[k])
        ) @ quat_to_rot(quat_from_axis_angle([0, 0, 1], roll[k]))
        R.append(R0 @ E)
    worlds = []
    for k in range(n):
        v_C = (pC[k + 1] - pC[k]) / dt
        dR = R[k].T @ R[k + 1]  # ~ I + skew(omega_C dt)
        w_C = np.array([dR[2, 1] - dR[1, 2], dR[0, 2] - dR[2, 0], dR[1, 0] - dR[0, 1]]) / (2 * dt)
        v_N = np.array([speed * math.cos(yaw[k]), speed * math.sin(yaw[k]), 0.0])
        worlds.append(
            RenderWorld(
                t_s=float(t[k]), R_W_C=R[k], p_C_in_W=pC[k], p_N_in_W=pN[k], yaw_N_rad=float(yaw[k]),
                v_C_in_W=v_C, omega_C_in_C=w_C, v_N_in_W=v_N, omega_N_z_rad_s=float(yaw_rate[k]),
            )
        )
    return worlds


def bench_render(n: int = 600, seed: int = 0, pin: bool = True, cfg: RenderConfig | None = None,
                 save_dir: str | Path | None = None) -> dict:
    """Time ``CameraRenderer.render`` over ``pose_sequence(n)`` (one core when pin)."""
    if n < 1:
        raise ValueError("n must be >= 1")
    if pin:
        from uav_agent.control.bench import pin_to_one_core

        pin_to_one_core()
    threads = cv2.getNumThreads()
    cv2.setNumThreads(1)
    try:
        cfg = cfg or load_sim_config().render
        K, dist, size = default_calibration()
        bundle, _ = synthetic_bundle()
        renderer = CameraRenderer(K, dist, size, cfg, np.random.default_rng(seed), bundle=bundle)
        worlds = pose_sequence(n, seed, cfg.rate_hz)
        renderer.render(worlds[0])  # warm-up (first-touch of the buffers)
        ms, cpu = [], []
        for k, w in enumerate(worlds):
            t0, c0 = time.perf_counter(), time.thread_time()
            img = renderer.render(w)
            ms.append((time.perf_counter() - t0) * 1e3)
            cpu.append((time.thread_time() - c0) * 1e3)
            if save_dir is not None and k % 60 == 0:
                Path(save_dir).mkdir(parents=True, exist_ok=True)
                cv2.imwrite(str(Path(save_dir) / f"frame_{k:04d}.png"), img)
    finally:
        cv2.setNumThreads(threads)
    a, b = np.asarray(ms), np.asarray(cpu)
    return {"p50": float(np.percentile(a, 50)), "p99": float(np.percentile(a, 99)), "mean": float(a.mean()), "n": n,
            "cpu_p50": float(np.percentile(b, 50)), "cpu_p99": float(np.percentile(b, 99))}


def example_frames() -> dict[str, np.ndarray]:
    """A few frames to look at (``docs/render/``): close (1 m) and far (5 m) views of the
    synthetic tag layout, a low, tilted view with the horizon, and one mosaic of the same view
    motion-blurred, under-exposed and over-exposed (half size)."""
    cfg = load_sim_config().render
    K, _, size = default_calibration()
    dist = np.array([-0.06, 0.01, 0.0, 0.0, 0.0])  # a mild wide-angle barrel, as a calibration would give
    bundle, _ = synthetic_bundle()
    p_N = np.array([4.0, -7.0, 0.0])
    yaw = 0.5
    v_N = 2.0 * np.array([math.cos(yaw), math.sin(yaw), 0.0])

    def world(offset, look=(0.0, 0.0, 0.0), v_C=(0.0, 0.0, 0.0), w_C=(0.0, 0.0, 0.0), v_ugv=None):
        c = p_N + np.asarray(offset, float)
        return RenderWorld(t_s=0.0, R_W_C=look_at(c, p_N + np.asarray(look, float)), p_C_in_W=c, p_N_in_W=p_N,
                           yaw_N_rad=yaw, v_C_in_W=np.asarray(v_C, float), omega_C_in_C=np.asarray(w_C, float),
                           v_N_in_W=v_N if v_ugv is None else np.asarray(v_ugv, float))

    def render(w, **updates):
        exp = cfg.exposure.model_copy(update={"drift_sigma": 0.0, "step_rate_hz": 0.0, **updates})
        cfg_e = cfg.model_copy(update={"exposure": exp})
        r = CameraRenderer(K, dist, size, cfg_e, np.random.default_rng(0), bundle=bundle)
        return r.render(w)

    out = {
        "close_1m": render(world([0.45, -0.3, 0.85], v_C=v_N, v_ugv=v_N)),
        "far_5m": render(world([3.2, 2.0, 3.2], v_C=v_N, v_ugv=v_N)),
        "tilted_horizon": render(world([-2.6, 0.8, 1.2], look=(0.8, -0.2, 0.0), v_C=v_N, v_ugv=v_N)),
    }
    w = world([1.6, -0.8, 1.5], v_C=v_N + [2.5, -2.0, 0.0], w_C=(0.6, -0.8, 0.4))
    tiles = [render(w, exposure_time_s=0.012), render(w, gain=0.45), render(w, gain=1.9)]
    half = [cv2.resize(t, (size[0] // 2, size[1] // 2), interpolation=cv2.INTER_AREA) for t in tiles]
    half.append(cv2.resize(render(world([1.6, -0.8, 1.5], v_ugv=np.zeros(3))), (size[0] // 2, size[1] // 2),
                           interpolation=cv2.INTER_AREA))
    out["blur_dark_bright_still"] = np.vstack([np.hstack(half[:2]), np.hstack(half[2:])])
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m sim.render.bench", description="render_ms on one core")
    ap.add_argument("--frames", type=int, default=600, help="frames to render (default 600, 20 s at 30 Hz)")
    ap.add_argument("--seed", type=int, default=0, help="flight and noise seed (default 0)")
    ap.add_argument("--save", default=None, help="folder for every 60th frame as PNG (default: none)")
    ap.add_argument("--examples", default=None, help="write the example frames as PNG into this folder and exit")
    args = ap.parse_args(argv)
    if args.examples:
        Path(args.examples).mkdir(parents=True, exist_ok=True)
        for name, img in example_frames().items():
            cv2.imwrite(str(Path(args.examples) / f"{name}.png"), img, [cv2.IMWRITE_PNG_COMPRESSION, 9])
        return 0
    if args.frames < 1:
        print("--frames must be >= 1", file=sys.stderr)
        return 2
    print(json.dumps(bench_render(args.frames, args.seed, save_dir=args.save)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
