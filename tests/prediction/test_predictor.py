"""The deployed predictor: ZOH at initialization, clipping, buffer/online == batch, factory, bench."""

import subprocess
import sys

import numpy as np
import pytest
import torch

from common.interfaces import UGVMotion
from uav_agent.prediction.data import Standardizer, make_windows, read_log
from uav_agent.prediction.factory import make_predictor
from uav_agent.prediction.network import build_model
from uav_agent.prediction.tcn import LoadedModel, TCNPredictor, load_model
from uav_agent.prediction.train import make_checkpoint, save_checkpoint
from uav_agent.prediction.zoh import ZOHPredictor


def _checkpoint(tmp_path, cfg, name, head_bias=None, head_weight_scale=0.0, seed=0):
    torch.manual_seed(seed)
    model = build_model(cfg.model, cfg.window)
    with torch.no_grad():
        if head_weight_scale:
            model.head_out.weight.normal_(std=head_weight_scale)
        if head_bias is not None:
            model.head_out.bias.fill_(head_bias)
    std = Standardizer(np.array([0.0, 0.0]), np.array([1.0, 0.5]))
    rng = (np.array([-3.0, -1.0]), np.array([3.0, 1.0]))
    return save_checkpoint(make_checkpoint(model, cfg, std, rng, {}), tmp_path / name)


def _history(n, rate=50.0, seed=0):
    r = np.random.default_rng(seed)
    return [UGVMotion(i / rate, 2.0 + 0.01 * i, float(r.normal(0, 1)), float(r.normal(0, 0.3))) for i in range(n)]


def test_untrained_tcn_predictor_equals_zoh(tmp_path, tiny_cfg):
    path = _checkpoint(tmp_path, tiny_cfg, "init.pt")
    tcn, zoh = TCNPredictor(model_path=path), ZOHPredictor()
    hist = _history(60)
    for k in range(30, 60):
        h = tuple(hist[: k + 1])
        for t in (hist[k].stamp_s, hist[k].stamp_s + 0.01):
            assert np.allclose(tcn.predict(h, t), zoh.predict(h, t), atol=1e-5)
    assert tcn.inferences == 30  # once per new 50 Hz frame, not per MPC call


def test_outputs_clipped_to_widened_training_range(tmp_path, tiny_cfg):
    path = _checkpoint(tmp_path, tiny_cfg, "big.pt", head_bias=100.0)
    m = LoadedModel(path)
    y = m.predict(np.zeros((3, 25, 2)))
    assert np.allclose(y[..., 0], 3.0 + 0.2 * 6.0) and np.allclose(y[..., 1], 1.0 + 0.2 * 2.0)
    m2 = LoadedModel(_checkpoint(tmp_path, tiny_cfg, "neg.pt", head_bias=-100.0))
    assert np.allclose(m2.predict(np.zeros((1, 25, 2)))[..., 0], -3.0 - 1.2)


def test_online_buffer_matches_batch_windows(tmp_path, tiny_cfg, sim_log_path):
    path = _checkpoint(tmp_path, tiny_cfg, "rand.pt", head_weight_scale=0.05, seed=2)
    m = load_model(str(path))
    log = read_log(sim_log_path)
    seg = log.segments[0]
    w = make_windows(log, m.cfg)
    batch = m.predict(w.x[:40])
    pred = TCNPredictor(model_path=path)
    for i in range(24 + 40):
        pred.push(UGVMotion(float(seg["t"][i]), float(seg["v_x"][i]), float(seg["a_x"][i]), float(seg["omega_z"][i])))
        if i >= 24:
            series = pred.infer()
            assert np.allclose(series[1:], batch[i - 24], atol=1e-5)
            assert np.allclose(series[0], [seg["a_x"][i], seg["omega_z"][i]], atol=1e-6)


def test_alignment_to_mpc_steps_and_gaps(tmp_path, tiny_cfg):
    path = _checkpoint(tmp_path, tiny_cfg, "rand2.pt", head_weight_scale=0.05, seed=3)
    pred = TCNPredictor(model_path=path)
    hist = tuple(_history(30))
    pred.update(hist)
    stamp, series = pred.latest_series
    offs = np.concatenate([[0.0], np.arange(1, 21) * 0.1])
    for dt_q in (0.0, 0.01, 0.03):
        _, a_x, w_z = pred.predict_primitives(hist, stamp + dt_q)
        q = dt_q + np.arange(20) * 0.1
        assert np.allclose(a_x, np.interp(q, offs, series[:, 0]))
        assert np.allclose(w_z, np.interp(q, offs, series[:, 1]))
    # a long gap restarts the buffer: constant history of the new sample
    late = UGVMotion(hist[-1].stamp_s + 1.0, 1.0, 0.5, 0.1)
    pred.update(hist + (late,))
    assert pred.restarts == 1 and np.allclose(pred.window_frames(), [0.5, 0.1])
    # a one-frame dropout holds the last value for the missing frame
    nxt = UGVMotion(late.stamp_s + 0.04, 1.0, 0.7, 0.2)
    pred.push(nxt)
    f = pred.window_frames()
    assert np.allclose(f[-1], [0.7, 0.2]) and np.allclose(f[-2], [0.5, 0.1])


def test_factory(tmp_path, tiny_cfg):
    assert isinstance(make_predictor("zoh"), ZOHPredictor)
    path = _checkpoint(tmp_path, tiny_cfg, "f.pt")
    p = make_predictor("tcn", model_path=path)
    assert p.name == "tcn" and p.horizon == 20 and p.dt_s == 0.1
    with pytest.raises(ValueError, match="unknown predictor"):
        make_predictor("lstm")
    with pytest.raises(FileNotFoundError):
        make_predictor("tcn", model_path=tmp_path / "missing.pt")


def test_zoh_path_does_not_import_torch():
    code = ("import sys; from uav_agent.prediction.factory import make_predictor; "
            "import uav_agent.prediction, uav_agent.cli; make_predictor('zoh'); "
            "assert 'torch' not in sys.modules, 'torch imported'")
    subprocess.run([sys.executable, "-c", code], check=True)


def test_bench_predictor(tmp_path, tiny_cfg):
    from uav_agent.prediction.tcn import bench_predictor

    r = bench_predictor(n=50, model_path=_checkpoint(tmp_path, tiny_cfg, "b.pt"), warmup=5)
    assert r["p50"] > 0 and r["p99"] >= r["p50"] and r["backend"] == "numpy"


def test_shipped_model_loads_and_beats_zoh_on_validation():
    from uav_agent.prediction.tcn import DEFAULT_MODEL_PATH

    if not DEFAULT_MODEL_PATH.exists():
        pytest.skip("no shipped model")
    m = load_model(str(DEFAULT_MODEL_PATH))
    t = m.training
    assert 1.30e6 <= m.n_parameters <= 1.40e6
    assert t["val_loss"] < t["zoh_val_loss"]
    p = make_predictor("tcn")
    assert p.predict(tuple(_history(40)), 0.8).shape == (20, 6)
