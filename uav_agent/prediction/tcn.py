"""The deployed TCN predictor (``TargetMotionPredictor``): circular buffer, inference, clipping.

Runtime (paper, "Implementation Details"): a 25-frame circular buffer of [a_x, omega_z] fed at the
frame rate (50 Hz) from the UGV-motion samples; one inference per new frame (so 50 Hz, not per
MPC call: the MPC runs at 100 Hz); the output is inverse-standardized and each channel clipped to
its training range widened by 20 % on each side. Between updates the MPC takes the latest
sequence, aligned to its own step times: the prediction is a time series at
stamp + [0, 0.1, ..., 2.0] s (stamp = time of the latest frame; the value at 0 is that frame),
linearly interpolated at t_s + k dt and held beyond 2 s. v_x starts from the latest speed
carried forward by a_x over the sample's age (as ``ZOHPredictor``), then
``common.model.target_motion_sequence`` propagates it with the predicted a_x.

Buffer rules: the first sample fills the whole buffer (a constant history); a sample less than
half a frame after the last accepted one is skipped (faster streams are decimated); missing
frames up to ``inference.max_frame_gap_s`` are filled by holding the last value; a longer gap,
or time going backwards, restarts the buffer.

The shipped model is a deployment file (``deploy``, .npz) that the default 'numpy' backend runs
(``fast.NumpyTCN``) without torch; torch is imported only to read a training checkpoint (.pt) and
for the 'torch' backend.
"""

from __future__ import annotations

import functools
import math
import os
import time
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from common.interfaces import UGVMotion
from uav_agent.prediction.base import TargetMotionPredictor
from uav_agent.prediction.config import CHANNELS, InferenceConfig, PredictorConfig
from uav_agent.prediction.data import Standardizer, clip_range

DEFAULT_MODEL_PATH = Path(__file__).resolve().parent / "models" / "tcn_sim.npz"
"""The shipped model's deployment file (numpy, no torch); its training checkpoint is the .pt beside it."""


class LoadedModel:
    """A model ready for inference: ``predict(x (B, T, 2) physical) -> (B, H, 2) physical,
    clipped``; plus the config it was trained with and its training record.

    ``path``: a deployment file (``.npz``, ``deploy``: numpy backend, no torch needed) or a
    training checkpoint (``.pt``: needs torch; the 'torch' backend needs one)."""

    def __init__(self, path: str | Path, backend: str = "numpy", clip_widen_fraction: float | None = None):
        from uav_agent.prediction.fast import NumpyTCN

        if Path(path).suffix == ".npz":
            from uav_agent.prediction.deploy import load_deployment

            if backend != "numpy":
                raise ValueError(f"{path}: a deployment file runs on the numpy backend only (the torch backend "
                                 "needs the .pt checkpoint)")
            dep = load_deployment(path)
            cfg, std, tr, training, n_params = (dep.cfg, dep.standardization, dep.train_range, dep.training,
                                                dep.n_parameters)
            self._net = NumpyTCN(dep.weights)
        else:
            from uav_agent.prediction.train import load_checkpoint

            model, cfg, ckpt = load_checkpoint(path)
            std, tr, training, n_params = (ckpt["standardization"], ckpt["train_range"], ckpt.get("training", {}),
                                           model.n_parameters())
            if backend == "numpy":
                from uav_agent.prediction.network import export_numpy

                self._net = NumpyTCN(export_numpy(model))
            elif backend == "torch":
                self._model = model
                self._net = self._torch_forward
            else:
                raise ValueError(f"unknown backend {backend!r} (numpy | torch)")
        self.path = str(path)
        self.cfg: PredictorConfig = cfg
        self.training: dict = training
        self.standardizer = Standardizer.from_dict(std)
        self.train_range = (np.asarray(tr["lo"], float), np.asarray(tr["hi"], float))
        f = cfg.inference.clip_widen_fraction if clip_widen_fraction is None else clip_widen_fraction
        self.clip_lo, self.clip_hi = clip_range(self.train_range, f)
        self.backend = backend
        self.n_parameters = n_params
        self._mean32 = self.standardizer.mean.astype(np.float32)
        self._std32 = self.standardizer.std.astype(np.float32)

    def _torch_forward(self, z: np.ndarray) -> np.ndarray:
        import torch

        with torch.inference_mode():
            return self._model(torch.from_numpy(np.ascontiguousarray(z, dtype=np.float32))).numpy()

    def predict_standardized(self, z: np.ndarray) -> np.ndarray:
        return self._net(z)

    def predict(self, x: np.ndarray, batch: int = 4096) -> np.ndarray:
        x = np.asarray(x, dtype=np.float32)
        if x.ndim != 3 or x.shape[1:] != (self.cfg.window.input_frames, len(CHANNELS)):
            raise ValueError(f"expected (B, {self.cfg.window.input_frames}, {len(CHANNELS)}), got {x.shape}")
        outs = []
        for i in range(0, x.shape[0], batch):
            z = (x[i : i + batch] - self._mean32) / self._std32
            outs.append(self._net(z) * self._std32 + self._mean32)
        y = np.concatenate(outs) if outs else np.zeros((0, self.cfg.window.output_steps, len(CHANNELS)), np.float32)
        return np.clip(y, self.clip_lo, self.clip_hi)


@functools.lru_cache(maxsize=4)
def load_model(path: str, backend: str = "numpy") -> LoadedModel:
    """Cached per process (trials build a predictor each; the weights load once)."""
    return LoadedModel(path, backend)


class TCNPredictor(TargetMotionPredictor):
    """The learned predictor; see the module docstring. ``model_path`` defaults to the shipped
    model (``DEFAULT_MODEL_PATH``); ``inference`` defaults to the checkpoint's own settings."""

    name = "tcn"

    def __init__(self, horizon: int = 20, dt_s: float = 0.1, model_path: str | Path | None = None,
                 inference: InferenceConfig | None = None, backend: str | None = None):
        super().__init__(horizon, dt_s)
        path = Path(model_path) if model_path is not None else DEFAULT_MODEL_PATH
        if not path.exists():
            raise FileNotFoundError(f"TCN checkpoint not found: {path} (train one with `copa predictor train`)")
        probe = load_model(str(path), "numpy" if backend is None else backend)
        self.inference = inference or probe.cfg.inference
        be = backend or self.inference.backend
        self.model = probe if be == probe.backend else load_model(str(path), be)
        w = self.model.cfg.window
        self.window = w
        self.frame_dt_s = w.frame_dt_s
        self.T = w.input_frames
        self._offsets_s = np.concatenate([[0.0], np.asarray(w.horizons_s)])  # (H_out + 1,)
        self._k_dt = np.arange(self.horizon) * self.dt_s
        self.inferences = 0
        self.restarts = 0
        self.reset()

    # ------------------------------------------------------------------ buffer

    def reset(self) -> None:
        self._buf = np.zeros((self.T, len(CHANNELS)), dtype=np.float32)
        self._head = 0  # index of the oldest frame
        self._last_t: float | None = None
        self._series: np.ndarray | None = None  # (H_out + 1, 2) physical at stamp + offsets
        self._series_stamp: float | None = None

    def _append(self, frame: np.ndarray) -> None:
        self._buf[self._head] = frame
        self._head = (self._head + 1) % self.T

    def window_frames(self) -> np.ndarray:
        """The buffer oldest first (T, 2), physical units."""
        return np.roll(self._buf, -self._head, axis=0)

    def push(self, sample: UGVMotion) -> bool:
        """Feed one sample; True if it became a frame (accepted into the buffer)."""
        t = float(sample.stamp_s)
        frame = np.array([sample.a_x, sample.omega_z], dtype=np.float32)
        if not np.all(np.isfinite(frame)) or not math.isfinite(t):
            return False
        if self._last_t is None or t < self._last_t - 1e-9 or t - self._last_t > self.inference.max_frame_gap_s:
            if self._last_t is not None:
                self.restarts += 1
            self._buf[:] = frame
            self._head = 0
            self._last_t = t
            return True
        dt = t - self._last_t
        if dt < 0.5 * self.frame_dt_s:
            return False
        missing = int(round(dt / self.frame_dt_s)) - 1
        last = self._buf[(self._head - 1) % self.T].copy()
        for _ in range(min(max(missing, 0), self.T)):
            self._append(last)
        self._append(frame)
        self._last_t = t
        return True

    def update(self, history: Sequence[UGVMotion]) -> bool:
        """Feed the samples of ``history`` newer than the last accepted one; infer once if any
        became a frame. True if a new prediction was made."""
        new = False
        if self._last_t is not None and history and history[-1].stamp_s < self._last_t - 1e-9:
            self.reset()  # the stream restarted (time went backwards)
        for s in history:
            if self._last_t is None or s.stamp_s > self._last_t + 1e-9:
                new |= self.push(s)
        if new:
            self.infer()
        return new

    def infer(self) -> np.ndarray:
        """Run the network on the buffer; store and return the series (H_out + 1, 2) physical."""
        x = self.window_frames()
        y = self.model.predict(x[None])[0]
        self._series = np.vstack([x[-1:], y]).astype(float)
        self._series_stamp = self._last_t
        self.inferences += 1
        return self._series

    # ------------------------------------------------------------------ predictor interface

    def predict_primitives(self, history: Sequence[UGVMotion], t_s: float):
        self.update(history)
        last = history[-1]
        age = min(max(float(t_s) - last.stamp_s, 0.0), self.inference.max_extrapolation_s)
        v_x0 = last.v_x + last.a_x * age
        if self._series is None:
            return v_x0, np.full(self.horizon, last.a_x), np.full(self.horizon, last.omega_z)
        q = max(float(t_s) - self._series_stamp, 0.0) + self._k_dt
        a_x = np.interp(q, self._offsets_s, self._series[:, 0])
        omega_z = np.interp(q, self._offsets_s, self._series[:, 1])
        return v_x0, a_x, omega_z

    @property
    def latest_series(self) -> tuple[float | None, np.ndarray | None]:
        """(stamp s, (H_out + 1, 2) [a_x, omega_z] at stamp + [0, 0.1, .., 2.0] s) of the last inference."""
        return self._series_stamp, self._series


def bench_predictor(n: int = 2000, model_path: str | Path | None = None, backend: str | None = None,
                    warmup: int = 100) -> dict:
    """``predictor_ms`` {p50, p99, n, backend}: wall time of one inference (buffer -> standardize
    -> network -> inverse -> clip) for one 25 x 2 window, pinned to one CPU core, one thread."""
    cpu_restore = None
    if hasattr(os, "sched_getaffinity"):
        cpu_restore = os.sched_getaffinity(0)
        os.sched_setaffinity(0, {min(cpu_restore)})
    torch_threads = None
    try:
        pred = TCNPredictor(model_path=model_path, backend=backend)
        if pred.model.backend == "torch":
            import torch

            torch_threads = torch.get_num_threads()
            torch.set_num_threads(1)
        rng = np.random.default_rng(0)
        for i in range(pred.T):
            pred.push(UGVMotion(i * pred.frame_dt_s, 1.0, float(rng.normal()), float(rng.normal(scale=0.3))))
        for _ in range(warmup):
            pred.infer()
        ts = np.empty(n)
        for i in range(n):
            t0 = time.perf_counter()
            pred.infer()
            ts[i] = time.perf_counter() - t0
        return {"p50": float(np.percentile(ts, 50) * 1e3), "p99": float(np.percentile(ts, 99) * 1e3), "n": int(n),
                "backend": pred.model.backend}
    finally:
        if torch_threads is not None:
            import torch

            torch.set_num_threads(torch_threads)
        if cpu_restore is not None:
            os.sched_setaffinity(0, cpu_restore)
