"""Loss, augmentation, a short training run, checkpoint round trip."""

import numpy as np
import pytest
import torch

from uav_agent.prediction.config import LossConfig
from uav_agent.prediction.data import build_dataset, read_log
from uav_agent.prediction.train import (
    CheckpointError, horizon_weights, load_checkpoint, predictor_loss, save_checkpoint, train,
)


def test_loss_weights_sum_to_one_and_decay():
    w = horizon_weights(20, 0.9)
    assert float(w.sum()) == pytest.approx(1.0, abs=1e-6)
    assert torch.all(w[1:] < w[:-1])
    assert float(w[1] / w[0]) == pytest.approx(0.9)
    assert float(horizon_weights(20, 1.0)[0]) == pytest.approx(1 / 20)


def test_loss_terms():
    y = torch.zeros(2, 20, 2)
    assert float(predictor_loss(y, y, LossConfig())) == 0.0
    # a constant offset of 1 in one channel: wMSE = sum_k w_k * 1 = 1, smoothness 0
    assert float(predictor_loss(y + torch.tensor([1.0, 0.0]), y, LossConfig())) == pytest.approx(1.0)
    ramp = torch.arange(20.0).reshape(1, 20, 1).expand(1, 20, 2) * 0.1
    no_s = float(predictor_loss(ramp, ramp, LossConfig(smooth_weight=0.0)))
    with_s = float(predictor_loss(ramp, ramp, LossConfig(smooth_weight=0.01)))
    assert no_s == 0.0 and with_s == pytest.approx(0.01 * 2 * 0.01)


@pytest.fixture(scope="module")
def trained(sim_log_path, tiny_cfg, tmp_path_factory):
    ds = build_dataset(read_log(sim_log_path), tiny_cfg)
    out = tmp_path_factory.mktemp("train")
    res = train(ds, tiny_cfg, out, progress=False, log=lambda s: None)
    return res, ds, out


def test_short_training_lowers_validation_loss(trained):
    res, _, out = trained
    t = res.checkpoint["training"]
    assert t["init_val_loss"] == pytest.approx(t["zoh_val_loss"], rel=1e-5)  # init == ZOH
    assert t["val_loss"] < t["init_val_loss"]
    assert (out / "model.pt").exists() and (out / "history.csv").read_text().count("\n") == 1 + t["epochs_run"]


def test_checkpoint_round_trip_identical_predictions(trained, tmp_path):
    res, ds, out = trained
    model, cfg, ckpt = load_checkpoint(out / "model.pt")
    x = torch.from_numpy(ds.standardizer.transform(ds.val.x[:64]).astype(np.float32))
    with torch.no_grad():
        assert torch.equal(model(x), res.model.eval()(x))
    assert ckpt["standardization"]["mean"] == list(ds.standardizer.mean)
    assert ckpt["train_range"]["lo"] == list(ds.train_range[0])
    assert cfg.model.channels == [16, 16, 16, 16]
    save_checkpoint(ckpt, tmp_path / "again.pt")
    m2, _, _ = load_checkpoint(tmp_path / "again.pt")
    with torch.no_grad():
        assert torch.equal(m2(x), model(x))


def test_load_rejects_other_files(tmp_path):
    (tmp_path / "x.pt").write_bytes(b"not a checkpoint")
    with pytest.raises(CheckpointError, match="not a readable"):
        load_checkpoint(tmp_path / "x.pt")
    torch.save({"format": "other"}, tmp_path / "y.pt")
    with pytest.raises(CheckpointError, match="not a copa-tcn-predictor"):
        load_checkpoint(tmp_path / "y.pt")


def test_fine_tune_starts_from_the_checkpoint_and_keeps_its_standardization(trained, sim_log_path, tiny_cfg, tmp_path):
    from uav_agent.prediction.train import init_standardizer

    res, ds, out = trained
    std = init_standardizer(out / "model.pt")
    assert np.allclose(std.mean, ds.standardizer.mean) and np.allclose(std.std, ds.standardizer.std)
    ds2 = build_dataset([read_log(sim_log_path), read_log(sim_log_path)], tiny_cfg, standardizer=std)
    assert len(ds2.train) == 2 * len(ds.train) and len(ds2.val) == 2 * len(ds.val)
    cfg1 = tiny_cfg.model_copy(update={"train": tiny_cfg.train.model_copy(update={"epochs": 1})})
    tuned = train(ds2, cfg1, tmp_path / "ft", progress=False, log=lambda s: None, init=out / "model.pt")
    t = tuned.checkpoint["training"]
    # the starting point is the trained network, not the ZOH of a fresh one
    assert t["init_val_loss"] == pytest.approx(res.checkpoint["training"]["val_loss"], rel=1e-4)
    assert t["init"]["path"] == str(out / "model.pt")
    assert tuned.checkpoint["standardization"] == res.checkpoint["standardization"]
    # a dataset standardized differently is refused, naming the fix
    with pytest.raises(ValueError, match="init_standardizer"):
        other = build_dataset(read_log(sim_log_path), tiny_cfg, standardizer=type(std)(std.mean + 1.0, std.std))
        train(other, cfg1, None, progress=False, log=lambda s: None, init=out / "model.pt")
    # another network is refused
    bigger = cfg1.model_copy(update={"model": cfg1.model.model_copy(update={"channels": [16, 16, 16, 32]})})
    with pytest.raises(ValueError, match="model settings differ"):
        train(ds2, bigger, None, progress=False, log=lambda s: None, init=out / "model.pt")


def test_training_writes_a_deployment_file_that_predicts_exactly_like_the_checkpoint(trained, tiny_cfg, tmp_path):
    """model.npz (numpy, no torch) beside model.pt: same config, same outputs; bad files named."""
    import numpy as np

    from uav_agent.prediction.deploy import DeploymentError, load_deployment
    from uav_agent.prediction.tcn import LoadedModel
    from uav_agent.prediction.train import export_deployment

    res, _, out = trained
    cfg = tiny_cfg
    npz = out / "model.npz"
    assert npz.is_file()
    pt, dep = LoadedModel(res.path), LoadedModel(npz)
    x = np.random.default_rng(1).normal(size=(32, cfg.window.input_frames, 2)).astype(np.float32)
    assert np.array_equal(pt.predict(x), dep.predict(x))
    assert dep.cfg == pt.cfg and dep.n_parameters == pt.n_parameters and dep.training["best_epoch"] >= 0
    assert export_deployment(res.path, tmp_path / "again.npz").is_file()
    assert load_deployment(tmp_path / "again.npz").n_parameters == pt.n_parameters
    (tmp_path / "bad.npz").write_bytes(b"not a zip")
    with pytest.raises(DeploymentError, match="bad.npz"):
        load_deployment(tmp_path / "bad.npz")
    with pytest.raises(ValueError, match="numpy backend only"):
        LoadedModel(npz, backend="torch")
