"""The TCN of the target-motion predictor (torch; import this module only where the TCN is used).

Shapes: input x (B, T, 2) standardized [a_x, omega_z] frames, oldest first, T = input_frames
(25 at 50 Hz); output (B, H, 2) standardized predictions at t + k * output_dt_s, k = 1..H.

Architecture (Bai, Kolter, Koltun 2018, "An Empirical Evaluation of Generic Convolutional and
Recurrent Networks for Sequence Modeling"): residual blocks, each two causal dilated 1-D
convolutions (left padding (k - 1) d), ReLU and dropout after each, a 1x1 convolution on the
shortcut where the width changes, ReLU after the sum. (Bai et al. also weight-normalize the
convolutions; plain convolutions are used here: same function class, simpler export.) An MLP
head maps the last temporal feature to the residual delta (H x 2):

    y_hat_k = y_latest + delta_k,      y_latest = x[:, -1, :]

The head's last layer (weight and bias) is initialized to zero, so an untrained network is exactly
the zero-order hold.

Only the last temporal feature reaches the head, so the forward pass computes each layer only at
the positions that feature depends on ("pruned" forward: 25 positions in the first block down to
1 in the last; ~5x fewer multiply-adds than the full sequence). ``features_full`` runs the plain
full-sequence convolutions; the two agree to float rounding (tested).
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from uav_agent.prediction.config import CHANNELS, ModelConfig, WindowConfig

N_CH = len(CHANNELS)


def _pruned_positions(T: int, kernel: int, dilations: list[int]) -> list[dict]:
    """Per block, which positions to compute and where their inputs are.

    Returns, per block b (first to last): ``in_pos`` (positions of the block input that are
    needed, sorted), ``mid_pos`` (positions of the first convolution's output), ``out_pos``; and
    index arrays into the padded position lists (index len(list) = a zero column, the causal
    padding): ``idx1`` (len(mid_pos), k) into in_pos, ``idx2`` (len(out_pos), k) into mid_pos,
    ``idx_short`` (len(out_pos),) into in_pos. Tap j of a kernel reads position t - (k - 1 - j) d.
    """
    out_needed = [T - 1]
    plan = []
    for d in reversed(dilations):
        out_pos = sorted(set(out_needed))
        mid_pos = sorted({t - j * d for t in out_pos for j in range(kernel) if t - j * d >= 0})
        in_pos = sorted({t - j * d for t in mid_pos for j in range(kernel) if t - j * d >= 0} | set(out_pos))
        plan.append({"d": d, "out_pos": out_pos, "mid_pos": mid_pos, "in_pos": in_pos})
        out_needed = in_pos
    plan.reverse()
    plan[0]["in_pos"] = list(range(T))  # the first block reads the whole window
    for p in plan:
        d = p["d"]
        in_ix = {t: i for i, t in enumerate(p["in_pos"])}
        mid_ix = {t: i for i, t in enumerate(p["mid_pos"])}
        pad_in, pad_mid = len(p["in_pos"]), len(p["mid_pos"])
        p["idx1"] = [[in_ix.get(t - (kernel - 1 - j) * d, pad_in) for j in range(kernel)] for t in p["mid_pos"]]
        p["idx2"] = [[mid_ix.get(t - (kernel - 1 - j) * d, pad_mid) for j in range(kernel)] for t in p["out_pos"]]
        p["idx_short"] = [in_ix[t] for t in p["out_pos"]]
    return plan


class TemporalBlock(nn.Module):
    """Two causal dilated convolutions + shortcut (1x1 when the width changes)."""

    def __init__(self, c_in: int, c_out: int, kernel: int, dilation: int, dropout: float):
        super().__init__()
        self.kernel, self.dilation = kernel, dilation
        self.conv1 = nn.Conv1d(c_in, c_out, kernel, dilation=dilation)
        self.conv2 = nn.Conv1d(c_out, c_out, kernel, dilation=dilation)
        self.downsample = nn.Conv1d(c_in, c_out, 1) if c_in != c_out else None
        self.drop = nn.Dropout(dropout)

    def full(self, x: torch.Tensor) -> torch.Tensor:
        """Full sequence: x (B, C_in, T) -> (B, C_out, T)."""
        pad = (self.kernel - 1) * self.dilation
        h = self.drop(F.relu(self.conv1(F.pad(x, (pad, 0)))))
        h = self.drop(F.relu(self.conv2(F.pad(h, (pad, 0)))))
        res = x if self.downsample is None else self.downsample(x)
        return F.relu(h + res)


def _tap_weight(conv: nn.Conv1d) -> torch.Tensor:
    """Conv1d weight (O, C, k) as a linear map on [tap 0 channels, tap 1 channels, ...]: (O, k C)."""
    w = conv.weight
    return w.permute(0, 2, 1).reshape(w.shape[0], -1)


class TCN(nn.Module):
    """The predictor network; see the module docstring. ``forward(x (B, T, 2)) -> (B, H, 2)``."""

    def __init__(self, cfg: ModelConfig, window: WindowConfig):
        super().__init__()
        self.cfg, self.window = cfg, window
        self.input_frames = window.input_frames
        self.horizon = window.output_steps
        widths = [N_CH] + list(cfg.channels)
        self.blocks = nn.ModuleList(
            TemporalBlock(widths[i], widths[i + 1], cfg.kernel_size, d, cfg.dropout)
            for i, d in enumerate(cfg.dilations)
        )
        self.head_hidden = nn.Linear(cfg.channels[-1], cfg.head_hidden)
        self.head_out = nn.Linear(cfg.head_hidden, self.horizon * N_CH)
        nn.init.zeros_(self.head_out.weight)
        nn.init.zeros_(self.head_out.bias)
        self.plan = _pruned_positions(self.input_frames, cfg.kernel_size, list(cfg.dilations))
        for b, p in enumerate(self.plan):
            self.register_buffer(f"idx1_{b}", torch.tensor(p["idx1"], dtype=torch.long), persistent=False)
            self.register_buffer(f"idx2_{b}", torch.tensor(p["idx2"], dtype=torch.long), persistent=False)
            self.register_buffer(f"idxs_{b}", torch.tensor(p["idx_short"], dtype=torch.long), persistent=False)

    def n_parameters(self) -> int:
        return sum(p.numel() for p in self.parameters())

    # ------------------------------------------------------------------ forward passes

    def features_full(self, x: torch.Tensor) -> torch.Tensor:
        """Last block's output over the whole sequence: x (B, T, 2) -> (B, C_last, T) (any T)."""
        h = x.transpose(1, 2)
        for blk in self.blocks:
            h = blk.full(h)
        return h

    def _last_feature(self, x: torch.Tensor) -> torch.Tensor:
        """The last temporal feature (B, C_last), computing only the positions it depends on."""
        h = x  # (B, P, C) layout: positions x channels
        for b, blk in enumerate(self.blocks):
            idx1 = getattr(self, f"idx1_{b}")
            idx2 = getattr(self, f"idx2_{b}")
            idxs = getattr(self, f"idxs_{b}")
            hp = F.pad(h, (0, 0, 0, 1))  # zero row = causal padding
            cols = hp[:, idx1, :].reshape(h.shape[0], idx1.shape[0], -1)
            m = blk.drop(F.relu(F.linear(cols, _tap_weight(blk.conv1), blk.conv1.bias)))
            mp = F.pad(m, (0, 0, 0, 1))
            cols = mp[:, idx2, :].reshape(h.shape[0], idx2.shape[0], -1)
            o = blk.drop(F.relu(F.linear(cols, _tap_weight(blk.conv2), blk.conv2.bias)))
            res = h[:, idxs, :]
            if blk.downsample is not None:
                res = F.linear(res, blk.downsample.weight[:, :, 0], blk.downsample.bias)
            h = F.relu(o + res)
        return h[:, -1, :]

    def head(self, feature: torch.Tensor, x: torch.Tensor) -> torch.Tensor:
        delta = self.head_out(F.relu(self.head_hidden(feature))).reshape(-1, self.horizon, N_CH)
        return x[:, -1:, :] + delta

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if x.dim() != 3 or x.shape[1] != self.input_frames or x.shape[2] != N_CH:
            raise ValueError(f"expected input (B, {self.input_frames}, {N_CH}), got {tuple(x.shape)}")
        return self.head(self._last_feature(x), x)

    def forward_full(self, x: torch.Tensor) -> torch.Tensor:
        """Same output via the full-sequence convolutions (reference for tests)."""
        return self.head(self.features_full(x)[:, :, -1], x)


def build_model(cfg: ModelConfig, window: WindowConfig) -> TCN:
    return TCN(cfg, window)


def export_numpy(model: TCN) -> dict:
    """Weights for ``uav_agent.prediction.fast.NumpyTCN`` (float32 numpy arrays, tap-major)."""
    out = {"blocks": []}
    with torch.no_grad():
        for blk in model.blocks:
            out["blocks"].append(
                {
                    "w1": _tap_weight(blk.conv1).T.contiguous().numpy().copy(),
                    "b1": blk.conv1.bias.numpy().copy(),
                    "w2": _tap_weight(blk.conv2).T.contiguous().numpy().copy(),
                    "b2": blk.conv2.bias.numpy().copy(),
                    "wd": None if blk.downsample is None else blk.downsample.weight[:, :, 0].T.contiguous().numpy().copy(),
                    "bd": None if blk.downsample is None else blk.downsample.bias.numpy().copy(),
                }
            )
        out["wh"] = model.head_hidden.weight.T.contiguous().numpy().copy()
        out["bh"] = model.head_hidden.bias.numpy().copy()
        out["wo"] = model.head_out.weight.T.contiguous().numpy().copy()
        out["bo"] = model.head_out.bias.numpy().copy()
    out["plan"] = model.plan
    out["horizon"] = model.horizon
    return out
