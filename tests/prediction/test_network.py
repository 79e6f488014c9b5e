"""The TCN: shapes, parameter count, causality, ZOH at initialization, pruned == full, numpy == torch."""

import numpy as np
import pytest
import torch

from uav_agent.prediction.config import PredictorConfig
from uav_agent.prediction.fast import NumpyTCN
from uav_agent.prediction.network import build_model, export_numpy


@pytest.fixture(scope="module")
def paper_model():
    cfg = PredictorConfig()
    torch.manual_seed(0)
    return build_model(cfg.model, cfg.window).eval(), cfg


def _randomize_head(model, seed=1):
    g = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        model.head_out.weight.copy_(0.05 * torch.randn(model.head_out.weight.shape, generator=g))
        model.head_out.bias.copy_(0.05 * torch.randn(model.head_out.bias.shape, generator=g))


def test_shapes_and_parameter_count(paper_model):
    model, cfg = paper_model
    n = model.n_parameters()
    print(f"TCN parameters: {n:,}")
    assert 1.30e6 <= n <= 1.40e6  # the paper's ~1.35 M
    y = model(torch.zeros(3, 25, 2))
    assert y.shape == (3, 20, 2)
    assert cfg.model.receptive_field >= cfg.window.input_frames
    with pytest.raises(ValueError, match=r"\(B, 25, 2\)"):
        model(torch.zeros(3, 24, 2))


def test_causal_features(paper_model):
    model, _ = paper_model
    x = torch.randn(2, 25, 2)
    f0 = model.features_full(x)
    for t in (0, 7, 23):
        x2 = x.clone()
        x2[:, t + 1 :, :] += torch.randn_like(x2[:, t + 1 :, :]) * 5.0
        f1 = model.features_full(x2)
        assert torch.equal(f0[:, :, : t + 1], f1[:, :, : t + 1]), f"features up to {t} changed by later inputs"
        assert not torch.allclose(f0[:, :, t + 1 :], f1[:, :, t + 1 :])


def test_initialization_is_zero_order_hold(paper_model):
    model, _ = paper_model
    x = torch.randn(4, 25, 2)
    y = model(x)
    assert torch.equal(y, x[:, -1:, :].expand(-1, 20, -1))


def test_pruned_forward_equals_full_and_numpy(paper_model):
    model, _ = paper_model
    _randomize_head(model)
    try:
        x = torch.randn(5, 25, 2)
        with torch.no_grad():
            a, b = model(x), model.forward_full(x)
        assert torch.allclose(a, b, atol=1e-5)
        assert not torch.allclose(a, x[:, -1:, :].expand(-1, 20, -1))
        n = NumpyTCN(export_numpy(model))(x.numpy())
        assert np.allclose(n, a.numpy(), atol=1e-5)
    finally:
        torch.nn.init.zeros_(model.head_out.weight)
        torch.nn.init.zeros_(model.head_out.bias)
