"""``copa bench --json``: MPC step time in the closed loop (one core), the same OCP with IPOPT,
the simulator's real-time factor with COPA in the loop (truth and tags perception), the UAV
agent's perception and control cycle, and the runtime's link latency.

Sections (``--skip`` takes their names; the process is pinned to one core throughout):

- always: ``mpc_step_ms`` / ``mpc_split_ms`` / ``sim_realtime_factor`` (truth perception, COPA on
  scenarios/circle_demo.yaml for ``--steps`` controller steps);
- ``tag_detect``: ``tag_detect_ms`` {p50, p99} of ``BundleDetector.detect`` (tags, edge-fitted
  corners, PnP, covariance) on ONE frame of the simulator's renderer at 640x480 set up from the
  agent's own perception files (its calibration with the lens distortion, its bundle): the bundle
  2.5 m away, 30 deg off its normal, 15 deg off the optical axis, noise, PSF and motion blur on
  (``uav_agent.perception.bench.BENCH_POSE``): every run a cold frame (the whole-frame search);
  ``tag_detect_stream_ms`` the same frame as a camera stream at the simulator's frame rate (each
  frame follows the last: the tracked search around the previous tags, ``detector.track``, with a
  whole-frame search every ``full_frame_every`` frames); ``tag_detect_frame`` says what it shows;
- ``render``: ``render_ms`` {p50, p99} of ``CameraRenderer.render`` over a 30 Hz following
  sequence 1-5 m from the UGV (``sim.render.bench.bench_render``);
- ``estimator``: ``estimator_ms`` {p50, p99} of one predict + one tag update at 100 Hz
  (``uav_agent.estimation.bench.bench_estimator``; ``cycle_*`` the whole estimator cycle);
- ``uav_loop``: COPA with ``tags`` perception in the closed loop (rendered frames at 30 Hz, the
  detector, the estimator) for ``--tags-steps`` controller steps: ``uav_loop_ms`` {p50, p99} is what
  one control cycle of ``copa uav`` computes from its inputs to its command -- the autopilot's
  attitude and the gimbal angle into the estimator, then ``UAVPipeline.step`` (estimator predict,
  observation, TCN/ZOH forecast, MPC, setpoint sanitizer) -- without the MAVLink/Zenoh I/O and
  without the detection, which runs on the agent's perception thread (``uav_frame_ms``: detection
  plus the estimator's tag update per frame, the same closed loop); ``sim_realtime_factor_tags``:
  simulated time over the wall time of the trial's steps (rendering, detection, estimator,
  controller, plant and recording; not the one-time setup of the controller and the renderer's
  textures, ``setup_s``) in the fastest of ``--tags-repeats`` runs (target >= 3). The fastest,
  as ``timeit`` reports: on a shared machine the slower runs measure the other tenants (this 2-core
  VM runs the same code up to ~30 % slower from one minute to the next); every run's figures,
  with the setup included too, are in ``sim_realtime_factor_tags_runs``;
- ``ipopt``, ``predictor``, ``ugv_link``: as before.
"""

from __future__ import annotations

import json
import math
import os
import sys
import time

from uav_agent.control.bench import pin_to_one_core, summarize_ms


class _TimingRecorder:
    """Wraps a Controller and keeps the MPC's own timing split of every step."""

    def __init__(self, inner):
        self.inner = inner
        self.name = inner.name
        self.total_ms: list[float] = []
        self.split_ms: dict[str, list[float]] = {}
        self.problems = []

    def reset(self, t_s: float) -> None:
        self.inner.reset(t_s)

    def step(self, obs):
        cmd = self.inner.step(obs)
        t = cmd.info.get("timing_ms", {})
        if t:
            self.total_ms.append(t["total"])
            for k, v in t.items():
                self.split_ms.setdefault(k, []).append(v)
        return cmd


def bench_closed_loop(steps: int, vehicle_path: str, sim_path: str) -> tuple[dict, list]:
    """COPA on the demo scenario for ``steps`` controller steps; returns (figures, MPC problems seen)."""
    from common.config import load_vehicle, with_overrides
    from sim.closed_loop import run_trial
    from sim.config import load_sim_config
    from sim.scenario import load_scenario
    from experiments.trial import controller_factory

    vehicle = load_vehicle(vehicle_path)
    sim_cfg = load_sim_config(sim_path)
    sc = load_scenario("scenarios/circle_demo.yaml")
    sc = with_overrides(sc, "--steps", duration_s=steps / sim_cfg.rates.controller_hz)
    holder = {}

    def factory(ref):
        holder["rec"] = _TimingRecorder(controller_factory("copa", vehicle, record=True)(ref))
        return holder["rec"]

    t0 = time.perf_counter()
    result = run_trial(sc, factory, vehicle, sim_cfg, record=False)
    wall = time.perf_counter() - t0
    rec = holder["rec"]
    figures = {
        "mpc_step_ms": summarize_ms(rec.total_ms),
        "mpc_split_ms": {k: summarize_ms(v) for k, v in rec.split_ms.items() if k != "total"},
        "sim_realtime_factor": result.metrics.duration_s / wall,
        "closed_loop_outcome": result.metrics.outcome.value,
        "closed_loop_status_counts": dict(result.status_counts),
    }
    return figures, getattr(rec.inner, "problems", [])


class _ControlCycleTimer:
    """Proxy of a ``UAVPipeline`` (``run_trial``'s ``wrap_pipeline`` hook) timing what one control
    cycle of ``copa uav`` computes: the attitude and gimbal inputs of the cycle plus ``step``
    (``cycle_ms``); and, apart, each frame's detection + tag update (``frame_ms``)."""

    def __init__(self, inner):
        self._inner = inner
        self._inputs_s = 0.0
        self.cycle_ms: list[float] = []
        self.frame_ms: list[float] = []

    def __getattr__(self, name):
        return getattr(self._inner, name)

    def on_attitude(self, *args):
        t0 = time.perf_counter()
        self._inner.on_attitude(*args)
        self._inputs_s += time.perf_counter() - t0

    def on_gimbal(self, *args):
        t0 = time.perf_counter()
        self._inner.on_gimbal(*args)
        self._inputs_s += time.perf_counter() - t0

    def on_frame(self, frame):
        t0 = time.perf_counter()
        det = self._inner.on_frame(frame)
        self.frame_ms.append(1e3 * (time.perf_counter() - t0))
        return det

    def step(self, t_s):
        t0 = time.perf_counter()
        cmd = self._inner.step(t_s)
        self.cycle_ms.append(1e3 * (self._inputs_s + time.perf_counter() - t0))
        self._inputs_s = 0.0
        return cmd


def bench_uav_loop(steps: int, vehicle_path: str, sim_path: str, repeats: int = 3) -> dict:
    """COPA with tags perception on the demo scenario for ``steps`` controller steps, ``repeats``
    times (see the module docstring): uav_loop_ms, uav_frame_ms (every run's samples),
    sim_realtime_factor_tags (the fastest run's loop) with every run's figures, and the outcome."""
    from common.config import load_vehicle, with_overrides
    from experiments.trial import controller_factory
    from sim.closed_loop import run_trial
    from sim.config import load_sim_config
    from sim.scenario import load_scenario

    vehicle = load_vehicle(vehicle_path)
    sim_cfg = load_sim_config(sim_path)
    sc = load_scenario("scenarios/circle_demo.yaml")
    sc = with_overrides(sc, "--tags-steps", duration_s=steps / sim_cfg.rates.controller_hz)
    cycle_ms: list[float] = []
    frame_ms: list[float] = []
    runs = []
    for _ in range(max(1, int(repeats))):
        holder: dict = {}

        def wrap(pipeline, holder=holder):
            holder["timer"] = _ControlCycleTimer(pipeline)
            return holder["timer"]

        result = run_trial(sc, controller_factory("copa", vehicle), vehicle, sim_cfg, record=False,
                           perception="tags", wrap_pipeline=wrap)
        cycle_ms += holder["timer"].cycle_ms
        frame_ms += holder["timer"].frame_ms
        sim_s, tm = result.metrics.duration_s, result.timing
        runs.append({"realtime_factor": sim_s / tm["loop_s"], "realtime_factor_with_setup": sim_s / tm["wall_s"],
                     "setup_s": tm["setup_s"], "loop_s": tm["loop_s"], "outcome": result.metrics.outcome.value,
                     "render_ms": {"p50": tm.get("render_ms_p50"), "p99": tm.get("render_ms_p99")}})
    best = max(runs, key=lambda r: r["realtime_factor"])
    return {
        "uav_loop_ms": {**summarize_ms(cycle_ms),
                        "what": "attitude + gimbal inputs and UAVPipeline.step (estimator predict, observation, "
                                "forecast, MPC, sanitizer) per control cycle, tags perception, no I/O, no detection"},
        "uav_frame_ms": {**summarize_ms(frame_ms), "what": "detection + estimator tag update per frame"},
        "sim_realtime_factor_tags": best["realtime_factor"],
        "sim_realtime_factor_tags_runs": runs,
        "closed_loop_tags_outcome": best["outcome"],
        "closed_loop_tags_render_ms": best["render_ms"],
    }


def rendered_bench_frame(sim_path: str = "sim.yaml", seed: int = 0):
    """(frame, perception setup, description): one 640x480 frame of the simulator's renderer with the agent's
    calibration and bundle at ``uav_agent.perception.bench.BENCH_POSE``, the camera moving 0.5 m/s
    and 0.2 rad/s relative to a UGV driving at 2 m/s (motion blur), noise and PSF on."""
    import math

    import numpy as np

    from sim.config import load_sim_config
    from sim.render.camera import make_renderer
    from sim.render.world import RenderWorld
    from uav_agent.perception.bench import BENCH_POSE
    from uav_agent.perception.setup import load_perception
    from uav_agent.perception.synthetic import camera_pose_looking_at

    setup = load_perception()
    R_C_N, p_N_in_C = camera_pose_looking_at(**BENCH_POSE)
    yaw = 0.4
    R_W_N = np.array([[math.cos(yaw), -math.sin(yaw), 0.0], [math.sin(yaw), math.cos(yaw), 0.0], [0.0, 0.0, 1.0]])
    p_N = np.array([12.0, -3.0, 0.0])
    v_N = 2.0 * np.array([math.cos(yaw), math.sin(yaw), 0.0])
    world = RenderWorld(t_s=1.0, R_W_C=R_W_N @ R_C_N.T, p_C_in_W=p_N + R_W_N @ (-R_C_N.T @ p_N_in_C), p_N_in_W=p_N,
                        yaw_N_rad=yaw, v_C_in_W=v_N + np.array([0.3, -0.4, 0.0]),
                        omega_C_in_C=np.array([0.15, -0.1, 0.1]), v_N_in_W=v_N)
    renderer = make_renderer(setup, load_sim_config(sim_path), np.random.default_rng(seed))
    frame = renderer.render(world)
    return frame, setup, {"source": "sim.render (the agent's calibration and bundle)", "size_px": list(frame.shape[::-1]),
                          **BENCH_POSE}


def bench_tag_detect_rendered(n: int, sim_path: str) -> dict:
    """tag_detect_ms on the rendered bench frame, and what the detector found in it."""
    from sim.config import load_sim_config
    from uav_agent.perception.bench import bench_tag_detect
    from uav_agent.perception.detector import BundleDetector
    from uav_agent.perception.types import CameraFrame

    frame, setup, desc = rendered_bench_frame(sim_path)
    det = BundleDetector(setup.bundle, setup.calibration, setup.config).detect(CameraFrame(stamp_s=0.0, image=frame))
    desc["tags_found"] = list(det.pose.tag_ids) if det.pose is not None else []
    desc["reason"] = det.reason
    if det.pose is None:  # timing a frame the detector cannot use would time the wrong path
        raise RuntimeError(f"the rendered bench frame shows no bundle pose ({det.reason})")
    timing = bench_tag_detect(n, frame=frame, bundle=setup.bundle, calib=setup.calibration, cfg=setup.config)
    stream = bench_tag_detect(n, frame=frame, bundle=setup.bundle, calib=setup.calibration, cfg=setup.config,
                              stream_rate_hz=load_sim_config(sim_path).render.rate_hz)
    return {"tag_detect_ms": timing, "tag_detect_stream_ms": stream, "tag_detect_frame": desc}


def reference_loop_ms(repeats: int = 5) -> float:
    """Best-of-``repeats`` wall time (ms) of a fixed pure-Python loop: how fast this machine runs
    Python at the moment, to read the other figures against (a shared VM's speed drifts)."""
    best = math.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        acc = 0
        for i in range(200_000):
            acc += i & 7
        best = min(best, time.perf_counter() - t0)
    return 1e3 * best


def run_bench(args) -> int:
    skip = set(args.skip) if isinstance(args.skip, (list, tuple, set)) else {s.strip() for s in str(args.skip).split(",") if s.strip()}
    cpu = pin_to_one_core()
    out: dict = {"machine": {"cpu_pinned": cpu, "cores_available": os.cpu_count(), "python": sys.version.split()[0],
                             "load_average_1min": os.getloadavg()[0],
                             "reference_loop_ms_start": reference_loop_ms()}}
    figures, problems = bench_closed_loop(args.steps, args.vehicle, args.sim_config)
    out.update(figures)
    samples = getattr(args, "samples", 1000)
    if "tag_detect" not in skip:
        out.update(bench_tag_detect_rendered(samples, args.sim_config))
    if "render" not in skip:
        from sim.render.bench import bench_render

        out["render_ms"] = bench_render(n=samples)
    if "estimator" not in skip:
        from uav_agent.estimation.bench import bench_estimator

        out["estimator_ms"] = bench_estimator(n=samples)
    if "uav_loop" not in skip:
        out.update(bench_uav_loop(getattr(args, "tags_steps", 3000), args.vehicle, args.sim_config,
                                  getattr(args, "tags_repeats", 3)))
    if "ipopt" not in skip:
        from uav_agent.control.bench import bench_ipopt

        out["ipopt_step_ms"] = bench_ipopt(problems, n_steps=args.ipopt_steps, vehicle_path=args.vehicle)
        out["speedup_vs_ipopt_p50"] = out["ipopt_step_ms"]["p50"] / out["mpc_step_ms"]["p50"]
    if "predictor" not in skip:
        from uav_agent.prediction.tcn import bench_predictor

        out["predictor_ms"] = bench_predictor(n=2000)
    if "ugv_link" not in skip:
        try:
            from experiments.bench_ugv import bench_ugv_link
        except ModuleNotFoundError:
            out["ugv_link_ms"] = None
        else:
            out["ugv_link_ms"] = bench_ugv_link()
    out["machine"]["reference_loop_ms_end"] = reference_loop_ms()
    if args.json:
        print(json.dumps(out, indent=2))
    else:
        for k, v in out.items():
            print(f"{k}: {v}")
    return 0
