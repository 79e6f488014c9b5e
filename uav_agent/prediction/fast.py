"""Numpy forward pass of the TCN (no torch): the deployed inference path.

Same pruned computation as ``uav_agent.prediction.network.TCN._last_feature`` on weights exported
by ``network.export_numpy`` (float32, tap-major: a convolution is a matmul on the concatenated
taps). One 25 x 2 window costs ~6 M multiply-adds; see ``bench_predictor``.
"""

from __future__ import annotations

import numpy as np


class NumpyTCN:
    """``__call__(x (B, T, 2) float32 standardized) -> (B, H, 2)`` (eval mode: no dropout)."""

    def __init__(self, weights: dict):
        self.blocks = []
        for blk, plan in zip(weights["blocks"], weights["plan"]):
            self.blocks.append(
                (
                    np.asarray(plan["idx1"], dtype=np.intp),
                    np.asarray(plan["idx2"], dtype=np.intp),
                    np.asarray(plan["idx_short"], dtype=np.intp),
                    blk["w1"], blk["b1"], blk["w2"], blk["b2"], blk["wd"], blk["bd"],
                )
            )
        self.wh, self.bh, self.wo, self.bo = weights["wh"], weights["bh"], weights["wo"], weights["bo"]
        self.horizon = int(weights["horizon"])

    def __call__(self, x: np.ndarray) -> np.ndarray:
        x = np.asarray(x, dtype=np.float32)
        B = x.shape[0]
        h = x
        for idx1, idx2, idxs, w1, b1, w2, b2, wd, bd in self.blocks:
            hp = np.concatenate([h, np.zeros((B, 1, h.shape[2]), np.float32)], axis=1)
            m = hp[:, idx1, :].reshape(B, idx1.shape[0], -1) @ w1
            m += b1
            np.maximum(m, 0.0, out=m)
            mp = np.concatenate([m, np.zeros((B, 1, m.shape[2]), np.float32)], axis=1)
            o = mp[:, idx2, :].reshape(B, idx2.shape[0], -1) @ w2
            o += b2
            np.maximum(o, 0.0, out=o)
            res = h[:, idxs, :]
            if wd is not None:
                res = res @ wd + bd
            h = np.maximum(o + res, 0.0)
        f = h[:, -1, :]
        z = np.maximum(f @ self.wh + self.bh, 0.0)
        delta = (z @ self.wo + self.bo).reshape(B, self.horizon, -1)
        return x[:, -1:, :] + delta
