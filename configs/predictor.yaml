# Learned target-motion predictor (uav_agent/prediction). Schema: uav_agent/prediction/config.py
# (PredictorConfig). Defaults = the paper's table "Target-Motion Predictor Hyperparameters".
window:
  frame_rate_hz: 50.0          # input frames (and logs, resampled to this rate)
  input_frames: 25             # 25 x 2 input window (0.5 s)
  output_steps: 20             # 20 x 2 outputs ...
  output_dt_s: 0.1             # ... at 10 Hz: lead times 0.1 .. 2.0 s
log:                           # motion-log reader (format: uav_agent/prediction/README.md)
  max_gap_s: 0.1               # a longer step between rows is a gap
  on_gap: error                # error | split (cut the log there, no window crosses the gap)
  min_rate_hz: 40.0
  max_rate_hz: 60.0
  max_errors_listed: 20
preprocess:
  cutoff_hz: 5.0               # Butterworth, zero-phase (sosfiltfilt) on recorded logs
  filter_order: 2
  filter_inputs: false         # inputs = the estimator's causal output, as deployed (see config.py)
  split: [0.8, 0.15, 0.05]     # chronological train / val / test
model:
  channels: [128, 192, 256, 320]
  kernel_size: 3
  dilations: [1, 2, 4, 8]      # receptive field 61 frames >= 25
  dropout: 0.2
  head_hidden: 160             # MLP head 320 -> 160 -> 40: 1,347,656 parameters in all
loss:
  gamma: 0.9                   # geometric horizon weights
  smooth_weight: 0.01          # lambda_s, first-difference smoothness
augment:
  enabled: true
  scale_range: [0.8, 1.2]      # per-channel amplitude factor (inputs and targets)
  input_noise_sigma: 0.05      # Gaussian noise on inputs, standardized units
train:
  lr_max: 5.0e-4               # cosine 5e-4 -> 1e-6
  lr_min: 1.0e-6
  weight_decay: 1.0e-3         # AdamW
  batch_size: 256
  epochs: 500
  patience: 60                 # early stopping on the validation loss
  seed: 0
  windows_per_epoch: null      # null: every training window each epoch (paper)
  eval_batch_size: 2048
  val_stride: 1                # validate on every n-th validation window
  num_threads: null            # torch default
inference:
  clip_widen_fraction: 0.2     # clip to the training range widened 20 % per side
  max_frame_gap_s: 0.1         # a longer gap between UGV samples restarts the buffer
  max_extrapolation_s: 0.1     # v_x carried forward by a_x * age, at most this long
  backend: numpy               # numpy (pruned forward, ~0.3 ms) | torch
record_sim:                    # copa predictor record-sim --profile NAME
  default_profile: train
  profiles:
    train:                     # training envelope: switching every 1-8 s, steps and ramps
      segment_s: [1.0, 8.0]
      speed_range_m_s: [0.0, 10.0]
      yaw_rate_range_rad_s: [-1.0, 1.0]
      change_speed_probability: 0.7
      change_yaw_probability: 0.7
      ramp_probability: 0.4
      ramp_s: [0.5, 3.0]
      stop_probability: 0.08
      straight_probability: 0.15
    periodic10:                # held-out: the paper's random scenario (both commands stepped every 10 s)
      segment_s: [10.0, 10.0]
      speed_range_m_s: [0.0, 10.0]
      yaw_rate_range_rad_s: [-1.0, 1.0]
      change_speed_probability: 1.0
      change_yaw_probability: 1.0
      ramp_probability: 0.0
      ramp_s: [0.0, 0.0]
      stop_probability: 0.0
      straight_probability: 0.0
    fast:                      # held-out: fast switching (0.5-2 s), mostly steps, slow city speeds
      segment_s: [0.5, 2.0]
      speed_range_m_s: [0.0, 4.0]
      yaw_rate_range_rad_s: [-1.0, 1.0]
      change_speed_probability: 0.6
      change_yaw_probability: 0.6
      ramp_probability: 0.2
      ramp_s: [0.2, 1.0]
      stop_probability: 0.05
      straight_probability: 0.1
eval:
  bootstrap_samples: 1000      # paired moving-block bootstrap of E_c(h)
  block_s: 10.0                # block length, s of prediction times
  confidence: 0.95
  seed: 0
