"""UGV-motion logs and the predictor's training data (numpy/scipy only; no torch).

Log format (one file per recording; what ``copa predictor record-sim`` writes and what a user
brings from their own UGV)::

    t,v_x,a_x,omega_z[,extra columns...]
    0.000,1.2031,0.0412,-0.0127
    0.020,1.2040,0.0398,-0.0131
    ...

- a header row naming the columns, comma-separated, in any order; ``t`` (s, any origin),
  ``v_x`` (m/s, forward speed), ``a_x`` (m/s^2, longitudinal acceleration), ``omega_z`` (rad/s,
  yaw rate, positive counter-clockwise seen from above) are required, in the UGV frame N;
- one row per estimate at about 50 Hz (``window.frame_rate_hz``; the reader resamples linearly to
  exactly that rate); ``t`` strictly increasing;
- extra columns are allowed and ignored (e.g. raw ``left_ticks,right_ticks``, or the simulator's
  truth ``v_x_true,a_x_true,omega_z_true``); empty lines and lines starting with ``#`` are skipped.
- a_x and omega_z should be what the UGV streams to the UAV (``ugv_agent.odometry``'s output).

Problems are errors naming the line (1-based, as an editor shows it): a wrong field count, a
non-numeric or non-finite value, time that does not increase, a gap longer than
``log.max_gap_s`` (unless ``log.on_gap: split``: the log is cut there and no window crosses it),
a row rate outside [min_rate_hz, max_rate_hz].

Training data (paper, "Training Data"): both channels are zero-phase low-passed (Butterworth,
``preprocess.cutoff_hz``, ``scipy.signal.sosfiltfilt``) to make the targets; the inputs are the
estimator's causal output (or the filtered signal with ``preprocess.filter_inputs``). Windows:
input frames i-24..i, targets at frames i + 5 k, k = 1..20. The frames are split chronologically
80/15/5 and a window belongs to a split only if its whole span (input and targets) lies in it.
One standardization (per-channel mean and std of the training targets) is applied to inputs and
targets.
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from scipy import signal

from uav_agent.prediction.config import CHANNELS, LogConfig, PredictorConfig, PreprocessConfig, WindowConfig

REQUIRED_COLUMNS = ("t", "v_x", "a_x", "omega_z")
TRUTH_COLUMNS = ("v_x_true", "a_x_true", "omega_z_true", "speed_cmd", "yaw_rate_cmd")
"""Kept when present (simulated logs): the plant's truth and the command it held."""


class LogFormatError(ValueError):
    """A UGV-motion log that does not follow the format (the message lists the bad lines)."""


@dataclass
class MotionLog:
    """A log resampled to the frame rate, cut into contiguous segments.

    Each segment: dict of arrays (n,) ``t`` (s), ``v_x``, ``a_x``, ``omega_z`` and, when the file
    has them, the truth columns. ``gaps``: [(line, dt_s)] where the log was split.
    """

    path: str
    segments: list[dict[str, np.ndarray]]
    rows: int
    gaps: list[tuple[int, float]] = field(default_factory=list)

    @property
    def frames(self) -> int:
        return int(sum(len(s["t"]) for s in self.segments))

    @property
    def duration_s(self) -> float:
        return float(sum(s["t"][-1] - s["t"][0] for s in self.segments if len(s["t"])))


def write_log(path: str | Path, columns: dict[str, np.ndarray], fmt: str = "%.6g",
              formats: dict[str, str] | None = None) -> Path:
    """Write a log: ``columns`` name -> (n,) array, the required columns first, then the rest;
    ``t`` with 4 decimals, the others with ``fmt`` or their entry in ``formats``."""
    missing = [c for c in REQUIRED_COLUMNS if c not in columns]
    if missing:
        raise ValueError(f"write_log: missing required columns {missing}")
    names = list(REQUIRED_COLUMNS) + [c for c in columns if c not in REQUIRED_COLUMNS]
    data = np.column_stack([np.asarray(columns[c], dtype=float) for c in names])
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    formats = formats or {}
    fmts = ["%.4f"] + [formats.get(c, fmt) for c in names[1:]]
    np.savetxt(p, data, delimiter=",", header=",".join(names), comments="", fmt=fmts)
    return p


def read_log(path: str | Path, log_cfg: LogConfig | None = None, window: WindowConfig | None = None) -> MotionLog:
    """Read and check a log (module docstring), resample each segment to ``window.frame_rate_hz``."""
    log_cfg = log_cfg or LogConfig()
    window = window or WindowConfig()
    p = Path(path)
    if not p.exists():
        raise LogFormatError(f"{p}: no such file")
    errors: list[str] = []
    header: list[str] | None = None
    header_line = 0
    t_rows: list[tuple[int, list[float]]] = []
    with open(p, newline="", encoding="utf-8") as fh:
        for lineno, row in enumerate(csv.reader(fh), start=1):
            if not row or all(not c.strip() for c in row) or row[0].lstrip().startswith("#"):
                continue
            cells = [c.strip() for c in row]
            if header is None:
                header, header_line = cells, lineno
                missing = [c for c in REQUIRED_COLUMNS if c not in header]
                if missing:
                    raise LogFormatError(
                        f"{p}:{lineno}: header {header} lacks required column(s) {missing} "
                        f"(expected at least {','.join(REQUIRED_COLUMNS)})"
                    )
                if len(set(header)) != len(header):
                    raise LogFormatError(f"{p}:{lineno}: duplicate column names in header {header}")
                continue
            if len(cells) != len(header):
                errors.append(f"{p}:{lineno}: {len(cells)} fields, header has {len(header)}")
                continue
            vals = []
            bad = None
            for name, c in zip(header, cells):
                if name not in REQUIRED_COLUMNS and name not in TRUTH_COLUMNS:
                    continue
                try:
                    v = float(c)
                except ValueError:
                    bad = f"column '{name}' is not a number: {c!r}"
                    break
                if not math.isfinite(v):
                    bad = f"column '{name}' is not finite: {c!r}"
                    break
                vals.append(v)
            if bad:
                errors.append(f"{p}:{lineno}: {bad}")
                continue
            t_rows.append((lineno, vals))
    if header is None:
        raise LogFormatError(f"{p}: empty file (no header row)")
    used = [c for c in header if c in REQUIRED_COLUMNS or c in TRUTH_COLUMNS]
    if not t_rows and not errors:
        raise LogFormatError(f"{p}:{header_line}: no data rows after the header")
    lines = np.array([ln for ln, _ in t_rows], dtype=int)
    data = np.array([v for _, v in t_rows], dtype=float).reshape(-1, len(used))
    col = {name: data[:, i] for i, name in enumerate(used)}
    gaps: list[tuple[int, float]] = []
    cuts: list[int] = []
    if len(lines) > 1:
        dt = np.diff(col["t"])
        for i in np.flatnonzero(dt <= 0.0):
            errors.append(
                f"{p}:{lines[i + 1]}: time does not increase (t = {col['t'][i + 1]:.6g} s after "
                f"{col['t'][i]:.6g} s on line {lines[i]})"
            )
        for i in np.flatnonzero(dt > log_cfg.max_gap_s):
            gaps.append((int(lines[i + 1]), float(dt[i])))
            cuts.append(int(i + 1))
            if log_cfg.on_gap == "error":
                errors.append(
                    f"{p}:{lines[i + 1]}: gap of {dt[i]:.3f} s before this row (> log.max_gap_s = "
                    f"{log_cfg.max_gap_s} s; set log.on_gap: split to cut the log there)"
                )
        good = dt[(dt > 0.0) & (dt <= log_cfg.max_gap_s)]
        if good.size and not errors:
            rate = 1.0 / float(np.median(good))
            if not log_cfg.min_rate_hz <= rate <= log_cfg.max_rate_hz:
                errors.append(
                    f"{p}: median row rate {rate:.1f} Hz outside [{log_cfg.min_rate_hz}, "
                    f"{log_cfg.max_rate_hz}] Hz (the log must be ~{window.frame_rate_hz:g} Hz)"
                )
    if errors:
        shown = errors[: log_cfg.max_errors_listed]
        more = len(errors) - len(shown)
        tail = f"\n  ... and {more} more" if more > 0 else ""
        raise LogFormatError(f"{p}: {len(errors)} problem(s):\n  " + "\n  ".join(shown) + tail)
    bounds = [0] + cuts + [len(lines)]
    segments = []
    for a, b in zip(bounds[:-1], bounds[1:]):
        if b - a < 2:
            continue
        segments.append(_resample({k: v[a:b] for k, v in col.items()}, window.frame_rate_hz))
    return MotionLog(str(p), segments, rows=len(lines), gaps=gaps)


def _resample(seg: dict[str, np.ndarray], rate_hz: float) -> dict[str, np.ndarray]:
    """Linear interpolation onto t0 + i / rate_hz (identity for a log already on that grid)."""
    t = seg["t"]
    n = int(math.floor((t[-1] - t[0]) * rate_hz + 1e-6)) + 1
    grid = t[0] + np.arange(n) / rate_hz
    if len(t) == n and np.allclose(t, grid, atol=1e-6):
        return {k: v.copy() for k, v in seg.items()}
    return {k: (grid if k == "t" else np.interp(grid, t, v)) for k, v in seg.items()}


# --------------------------------------------------------------------------------------------
# Preprocessing
# --------------------------------------------------------------------------------------------


def zero_phase_lowpass(x: np.ndarray, cfg: PreprocessConfig, rate_hz: float) -> np.ndarray:
    """Butterworth low-pass forward and backward (no lag) along axis 0; x (n,) or (n, c)."""
    sos = signal.butter(cfg.filter_order, cfg.cutoff_hz, btype="low", fs=rate_hz, output="sos")
    x = np.asarray(x, dtype=float)
    padlen = min(3 * (2 * len(sos) + 1), x.shape[0] - 1)
    return signal.sosfiltfilt(sos, x, axis=0, padlen=max(padlen, 0))


@dataclass
class Standardizer:
    """Per-channel z = (y - mean) / std, fitted on training targets; mean, std (2,) physical units."""

    mean: np.ndarray
    std: np.ndarray

    @classmethod
    def fit(cls, y: np.ndarray, min_std: float = 1e-6) -> "Standardizer":
        y = np.asarray(y, dtype=float).reshape(-1, len(CHANNELS))
        return cls(y.mean(axis=0), np.maximum(y.std(axis=0), min_std))

    def transform(self, y: np.ndarray) -> np.ndarray:
        return (np.asarray(y) - self.mean) / self.std

    def inverse(self, z: np.ndarray) -> np.ndarray:
        return np.asarray(z) * self.std + self.mean

    def as_dict(self) -> dict:
        return {"mean": [float(v) for v in self.mean], "std": [float(v) for v in self.std]}

    @classmethod
    def from_dict(cls, d: dict) -> "Standardizer":
        return cls(np.asarray(d["mean"], dtype=float), np.asarray(d["std"], dtype=float))


@dataclass
class Windows:
    """x (n, T, 2) inputs and y (n, H, 2) targets, physical units; t_s (n,) time of the latest
    input frame; segment (n,) index of the log segment; v_x (n,) speed at the latest frame."""

    x: np.ndarray
    y: np.ndarray
    t_s: np.ndarray
    segment: np.ndarray
    v_x: np.ndarray

    def __len__(self) -> int:
        return int(self.x.shape[0])

    def subset(self, mask_or_idx) -> "Windows":
        return Windows(self.x[mask_or_idx], self.y[mask_or_idx], self.t_s[mask_or_idx],
                       self.segment[mask_or_idx], self.v_x[mask_or_idx])


def segment_signals(seg: dict[str, np.ndarray], cfg: PredictorConfig) -> tuple[np.ndarray, np.ndarray]:
    """(inputs (n, 2), targets (n, 2)) of one segment: targets zero-phase filtered; inputs the
    raw channels (or filtered with ``preprocess.filter_inputs``)."""
    raw = np.column_stack([seg[c] for c in CHANNELS])
    target = zero_phase_lowpass(raw, cfg.preprocess, cfg.window.frame_rate_hz)
    return (target if cfg.preprocess.filter_inputs else raw), target


def make_windows(log: MotionLog, cfg: PredictorConfig, frame_ranges: list[tuple[int, int, int]] | None = None) -> Windows:
    """All windows of the log (stride 1). ``frame_ranges``: [(segment, lo, hi)] keeps only windows
    whose whole span (input and targets) lies in frames [lo, hi) of that segment."""
    w = cfg.window
    T, S, F = w.input_frames, w.output_stride_frames, w.future_frames
    xs, ys, ts, segs, vs = [], [], [], [], []
    ranges = frame_ranges if frame_ranges is not None else [(i, 0, len(s["t"])) for i, s in enumerate(log.segments)]
    for si, lo, hi in ranges:
        seg = log.segments[si]
        inp, tgt = segment_signals(seg, cfg)
        first, last = lo + T - 1, hi - 1 - F  # latest-frame indices with a full span in [lo, hi)
        if last < first:
            continue
        idx = np.arange(first, last + 1)
        xi = idx[:, None] + np.arange(-T + 1, 1)[None, :]
        yi = idx[:, None] + S * np.arange(1, w.output_steps + 1)[None, :]
        xs.append(inp[xi])
        ys.append(tgt[yi])
        ts.append(seg["t"][idx])
        segs.append(np.full(len(idx), si))
        vs.append(seg["v_x"][idx])
    if not xs:
        T2 = (0, T, len(CHANNELS))
        return Windows(np.zeros(T2), np.zeros((0, w.output_steps, len(CHANNELS))), np.zeros(0), np.zeros(0, int), np.zeros(0))
    return Windows(np.concatenate(xs), np.concatenate(ys), np.concatenate(ts), np.concatenate(segs), np.concatenate(vs))


@dataclass
class Dataset:
    """Chronological split of one or several logs: windows per split, the standardization and the
    training range (lo, hi) (2,) of each channel (physical units, training targets)."""

    train: Windows
    val: Windows
    test: Windows
    standardizer: Standardizer
    train_range: tuple[np.ndarray, np.ndarray]
    frames: int
    info: dict


def split_frame_ranges(log: MotionLog, split: tuple[float, float, float]) -> dict[str, list[tuple[int, int, int]]]:
    """Frame ranges of each split over the concatenated segments, in time order."""
    lengths = [len(s["t"]) for s in log.segments]
    total = sum(lengths)
    edges = np.cumsum([0.0, *split]) * total
    edges = np.round(edges).astype(int)
    out: dict[str, list[tuple[int, int, int]]] = {"train": [], "val": [], "test": []}
    starts = np.cumsum([0] + lengths[:-1])
    for name, a, b in zip(("train", "val", "test"), edges[:-1], edges[1:]):
        for si, (s0, n) in enumerate(zip(starts, lengths)):
            lo, hi = max(a, s0), min(b, s0 + n)
            if hi > lo:
                out[name].append((si, int(lo - s0), int(hi - s0)))
    return out


def concat_windows(parts: list[Windows]) -> Windows:
    """The windows of several logs in one set (``segment`` stays per-log)."""
    return Windows(*(np.concatenate([getattr(w, f) for w in parts]) for f in ("x", "y", "t_s", "segment", "v_x")))


def build_dataset(logs: MotionLog | list[MotionLog], cfg: PredictorConfig,
                  standardizer: Standardizer | None = None) -> Dataset:
    """Windows of one or several logs, each split chronologically (``preprocess.split``) on its
    own, so every log contributes to train, validation and test. The standardization is fitted on
    the training targets of all logs unless ``standardizer`` is given (fine-tuning keeps the
    standardization the network was trained with); the training range is always these data's."""
    logs = [logs] if isinstance(logs, MotionLog) else list(logs)
    if not logs:
        raise ValueError("no motion log given")
    parts: dict[str, list[Windows]] = {"train": [], "val": [], "test": []}
    tgt = []
    for log in logs:
        ranges = split_frame_ranges(log, cfg.preprocess.split)
        split = {name: make_windows(log, cfg, r) for name, r in ranges.items()}
        if len(split["train"]) == 0:
            raise ValueError(f"{log.path}: no training windows (the log is too short: {log.frames} frames)")
        if len(split["val"]) == 0:
            raise ValueError(f"{log.path}: no validation windows (the log is too short: {log.frames} frames)")
        for name, w in split.items():
            parts[name].append(w)
        # the training targets: every filtered frame of the training ranges
        for si, lo, hi in ranges["train"]:
            tgt.append(segment_signals(log.segments[si], cfg)[1][lo:hi])
    tgt = np.concatenate(tgt)
    std = standardizer if standardizer is not None else Standardizer.fit(tgt)
    rng = (tgt.min(axis=0), tgt.max(axis=0))
    merged = {name: concat_windows(w) for name, w in parts.items()}
    info = {
        "log": ", ".join(log.path for log in logs),
        "logs": [log.path for log in logs],
        "rows": int(sum(log.rows for log in logs)),
        "frames": int(sum(log.frames for log in logs)),
        "duration_s": float(sum(log.duration_s for log in logs)),
        "gaps": int(sum(len(log.gaps) for log in logs)),
        "windows": {k: len(v) for k, v in merged.items()},
    }
    return Dataset(merged["train"], merged["val"], merged["test"], std, rng, info["frames"], info)


def clip_range(train_range: tuple[np.ndarray, np.ndarray], widen_fraction: float) -> tuple[np.ndarray, np.ndarray]:
    """Each channel's training range widened by ``widen_fraction`` of its width on each side."""
    lo, hi = (np.asarray(a, dtype=float) for a in train_range)
    w = hi - lo
    return lo - widen_fraction * w, hi + widen_fraction * w
