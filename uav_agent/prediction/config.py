"""Settings of the learned target-motion predictor (``configs/predictor.yaml``).

Every number of ``uav_agent.prediction`` (window sizes, filter, network, loss, optimiser,
augmentation, inference, simulated-log profiles, evaluation) lives here, with units in the field
names. The defaults are the paper's (Table "Target-Motion Predictor Hyperparameters").
"""

from __future__ import annotations

from pathlib import Path
from typing import Literal

from pydantic import Field, model_validator

from common.config import StrictModel, load_config

DEFAULT_CONFIG = "predictor.yaml"
CHANNELS = ("a_x", "omega_z")  # the two motion primitives, in this order everywhere


class WindowConfig(StrictModel):
    """Input history and output horizon of the network.

    Input: ``input_frames`` frames at ``frame_rate_hz`` ending at the latest frame (t - (n-1)/f .. t).
    Output: ``output_steps`` points at t + k * ``output_dt_s``, k = 1..output_steps.
    """

    frame_rate_hz: float = Field(50.0, gt=0.0, description="rate of the input frames (and of logs)")
    input_frames: int = Field(25, ge=2)
    output_steps: int = Field(20, ge=1)
    output_dt_s: float = Field(0.1, gt=0.0)

    @model_validator(mode="after")
    def _output_on_frames(self) -> "WindowConfig":
        n = self.output_dt_s * self.frame_rate_hz
        if abs(n - round(n)) > 1e-6 or round(n) < 1:
            raise ValueError("output_dt_s must be a whole number of frames (output_dt_s * frame_rate_hz)")
        return self

    @property
    def frame_dt_s(self) -> float:
        return 1.0 / self.frame_rate_hz

    @property
    def output_stride_frames(self) -> int:
        """Frames between output points (5 for 10 Hz outputs on 50 Hz frames)."""
        return int(round(self.output_dt_s * self.frame_rate_hz))

    @property
    def future_frames(self) -> int:
        """Frames after the latest input frame that the last target needs (100 for 2 s)."""
        return self.output_steps * self.output_stride_frames

    @property
    def horizons_s(self) -> list[float]:
        """Lead times of the outputs (s): [0.1, 0.2, ..., 2.0]."""
        return [round((k + 1) * self.output_dt_s, 9) for k in range(self.output_steps)]


class LogConfig(StrictModel):
    """Reading UGV-motion logs (CSV ``t,v_x,a_x,omega_z`` + extra columns)."""

    max_gap_s: float = Field(0.1, gt=0.0, description="a longer step between rows is a gap")
    on_gap: Literal["error", "split"] = Field(
        "error", description="'error': reject the log; 'split': report the gaps and never window across one"
    )
    min_rate_hz: float = Field(40.0, gt=0.0, description="median row rate below this is an error")
    max_rate_hz: float = Field(60.0, gt=0.0, description="median row rate above this is an error")
    max_errors_listed: int = Field(20, ge=1, description="problems listed in the error message")


class PreprocessConfig(StrictModel):
    """Zero-phase Butterworth low-pass (scipy ``sosfiltfilt``) of the recorded signals; split."""

    cutoff_hz: float = Field(5.0, gt=0.0, description="Butterworth cutoff")
    filter_order: int = Field(2, ge=1, le=8, description="order of the forward pass (filtfilt doubles it)")
    filter_inputs: bool = Field(
        False,
        description=(
            "also feed the zero-phase-filtered signal as the network input. False (default): the inputs "
            "are the estimator's causal output, as the deployed predictor sees it; a filtfilt'd input "
            "would carry information from after the window's last frame"
        ),
    )
    split: tuple[float, float, float] = Field((0.8, 0.15, 0.05), description="chronological train/val/test fractions")

    @model_validator(mode="after")
    def _check_split(self) -> "PreprocessConfig":
        if any(f < 0.0 for f in self.split) or abs(sum(self.split) - 1.0) > 1e-9 or self.split[0] <= 0.0:
            raise ValueError("split must be three non-negative fractions summing to 1 with train > 0")
        return self


class ModelConfig(StrictModel):
    """TCN (Bai et al. 2018): residual blocks of two causal dilated convolutions (ReLU, dropout)
    with a 1x1 shortcut where the width changes; an MLP head on the last temporal feature."""

    channels: list[int] = Field([128, 192, 256, 320], min_length=1)
    kernel_size: int = Field(3, ge=2)
    dilations: list[int] = Field([1, 2, 4, 8], min_length=1)
    dropout: float = Field(0.2, ge=0.0, lt=1.0)
    head_hidden: int = Field(160, ge=1, description="width of the MLP head's hidden layer")

    @model_validator(mode="after")
    def _check_blocks(self) -> "ModelConfig":
        if len(self.channels) != len(self.dilations):
            raise ValueError("channels and dilations must have one entry per residual block")
        if any(c < 1 for c in self.channels) or any(d < 1 for d in self.dilations):
            raise ValueError("channels and dilations must be positive")
        return self

    @property
    def receptive_field(self) -> int:
        """Frames one output sees: 1 + 2 (k - 1) sum(dilations) (two convolutions per block)."""
        return 1 + 2 * (self.kernel_size - 1) * sum(self.dilations)


class LossConfig(StrictModel):
    """L = sum_k w_k ||y_hat_k - y_k||^2 + smooth_weight * mean_k ||y_hat_k - y_hat_{k-1}||^2,
    w_k = gamma^k / sum_j gamma^j (standardized units)."""

    gamma: float = Field(0.9, gt=0.0, le=1.0)
    smooth_weight: float = Field(0.01, ge=0.0)


class AugmentConfig(StrictModel):
    """Online augmentation of training windows (physical units, then re-standardized)."""

    enabled: bool = True
    scale_range: tuple[float, float] = Field(
        (0.8, 1.2), description="per-channel amplitude factor, uniform, applied to inputs and targets"
    )
    input_noise_sigma: float = Field(0.05, ge=0.0, description="Gaussian noise on inputs, standardized units")

    @model_validator(mode="after")
    def _check_range(self) -> "AugmentConfig":
        lo, hi = self.scale_range
        if not 0.0 < lo <= hi:
            raise ValueError("scale_range must satisfy 0 < low <= high")
        return self


class TrainConfig(StrictModel):
    """AdamW, cosine learning rate per epoch, early stopping on the validation loss."""

    lr_max: float = Field(5e-4, gt=0.0)
    lr_min: float = Field(1e-6, ge=0.0)
    weight_decay: float = Field(1e-3, ge=0.0)
    batch_size: int = Field(256, ge=1)
    epochs: int = Field(500, ge=1, description="most epochs (the cosine schedule spans them)")
    patience: int = Field(60, ge=1, description="epochs without a better validation loss before stopping")
    seed: int = Field(0, ge=0)
    windows_per_epoch: int | None = Field(
        None, ge=1, description="training windows drawn (without replacement) per epoch; None: all"
    )
    eval_batch_size: int = Field(2048, ge=1)
    val_stride: int = Field(
        1, ge=1, description="validate on every n-th validation window (stride-1 windows are strongly correlated)"
    )
    num_threads: int | None = Field(None, ge=1, description="torch intra-op threads (None: torch's default)")


class InferenceConfig(StrictModel):
    """Deployment: circular buffer at the frame rate, inference on each new frame, clipping."""

    clip_widen_fraction: float = Field(
        0.2, ge=0.0, description="clip to [lo - f (hi - lo), hi + f (hi - lo)] of each channel's training range"
    )
    max_frame_gap_s: float = Field(0.1, gt=0.0, description="a longer gap between samples restarts the buffer")
    max_extrapolation_s: float = Field(0.1, ge=0.0, description="cap on v_x += a_x * age (as the ZOH predictor)")
    backend: Literal["numpy", "torch"] = Field(
        "numpy", description="'numpy': pruned forward on the exported weights (fast); 'torch': the module"
    )


class ProfileConfig(StrictModel):
    """Randomized UGV command profile for ``copa predictor record-sim``.

    The command changes at segment boundaries; segment lengths are uniform in ``segment_s``. At
    each boundary the speed and/or the yaw-rate command changes (each with its probability, at
    least one), by a step or by a linear ramp over ``ramp_s`` (probability ``ramp_probability``).
    New targets are uniform in the ranges; with ``stop_probability`` the UGV is commanded to a
    stop, with ``straight_probability`` a zero yaw rate.
    """

    segment_s: tuple[float, float] = (1.0, 8.0)
    speed_range_m_s: tuple[float, float] = (0.0, 10.0)
    yaw_rate_range_rad_s: tuple[float, float] = (-1.0, 1.0)
    change_speed_probability: float = Field(0.7, ge=0.0, le=1.0)
    change_yaw_probability: float = Field(0.7, ge=0.0, le=1.0)
    ramp_probability: float = Field(0.4, ge=0.0, le=1.0)
    ramp_s: tuple[float, float] = (0.5, 3.0)
    stop_probability: float = Field(0.08, ge=0.0, le=1.0)
    straight_probability: float = Field(0.15, ge=0.0, le=1.0)

    @model_validator(mode="after")
    def _check_ranges(self) -> "ProfileConfig":
        for name in ("segment_s", "speed_range_m_s", "yaw_rate_range_rad_s", "ramp_s"):
            lo, hi = getattr(self, name)
            if lo > hi:
                raise ValueError(f"{name}: low end above high end")
        if self.segment_s[0] <= 0.0 or self.ramp_s[0] < 0.0:
            raise ValueError("segment_s must be positive and ramp_s non-negative")
        if self.change_speed_probability + self.change_yaw_probability <= 0.0:
            raise ValueError("at least one of change_speed_probability, change_yaw_probability must be > 0")
        return self


class RecordSimConfig(StrictModel):
    """Simulated logs: UGV plant + wheel encoders (configs/vehicle.yaml, sim.yaml) + the UGV agent's
    odometry (``ugv_agent.odometry``). ``profiles``: named command profiles (``--profile``)."""

    default_profile: str = "train"
    profiles: dict[str, ProfileConfig] = Field(default_factory=lambda: {"train": ProfileConfig()})

    @model_validator(mode="after")
    def _default_exists(self) -> "RecordSimConfig":
        if self.default_profile not in self.profiles:
            raise ValueError(f"default_profile {self.default_profile!r} is not in profiles")
        return self


class EvalConfig(StrictModel):
    """E_c(h) with a paired moving-block bootstrap over prediction times."""

    bootstrap_samples: int = Field(1000, ge=10)
    block_s: float = Field(10.0, gt=0.0, description="bootstrap block length (s of prediction times)")
    confidence: float = Field(0.95, gt=0.0, lt=1.0)
    seed: int = Field(0, ge=0)
    reference_dt_s: float = Field(0.005, gt=0.0, description="step of the held-command reference forecast "
                                  "(simulated logs; a whole fraction of the frame period)")


class PredictorConfig(StrictModel):
    """``configs/predictor.yaml``."""

    window: WindowConfig = WindowConfig()
    log: LogConfig = LogConfig()
    preprocess: PreprocessConfig = PreprocessConfig()
    model: ModelConfig = ModelConfig()
    loss: LossConfig = LossConfig()
    augment: AugmentConfig = AugmentConfig()
    train: TrainConfig = TrainConfig()
    inference: InferenceConfig = InferenceConfig()
    record_sim: RecordSimConfig = RecordSimConfig()
    eval: EvalConfig = EvalConfig()

    @model_validator(mode="after")
    def _receptive_field(self) -> "PredictorConfig":
        if self.model.receptive_field < self.window.input_frames:
            raise ValueError(
                f"model receptive field ({self.model.receptive_field} frames) must cover the "
                f"input window ({self.window.input_frames} frames)"
            )
        if self.preprocess.cutoff_hz >= 0.5 * self.window.frame_rate_hz:
            raise ValueError("preprocess.cutoff_hz must be below the Nyquist rate of window.frame_rate_hz")
        return self


def load_predictor_config(path: str | Path = DEFAULT_CONFIG) -> PredictorConfig:
    """Load and validate ``configs/predictor.yaml`` (or another file); errors name the field."""
    return load_config(path, PredictorConfig)
