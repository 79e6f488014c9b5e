"""Training of the TCN (``copa predictor train``) and its checkpoint (torch; imported lazily).

Loss (paper, Eq. wMSE + smooth), in standardized units, y_hat and y (B, H, 2):

    L = sum_k w_k ||y_hat_k - y_k||^2  +  lambda_s / (H - 1) sum_{k>=1} ||y_hat_k - y_hat_{k-1}||^2
    w_k = gamma^k / sum_j gamma^j

AdamW (weight decay), cosine learning rate lr_max -> lr_min over ``train.epochs`` (per epoch),
batch 256, early stopping after ``train.patience`` epochs without a lower validation loss (the
best weights are kept), seeded (torch, numpy). Validation and test losses: the same loss, no
augmentation, dropout off.

Checkpoint (``torch.save`` of plain tensors/lists/dicts; loaded with ``weights_only=True``)::

    {"format": "copa-tcn-predictor", "version": 1,
     "state_dict": {...float32 tensors...},
     "config": PredictorConfig.model_dump() (window, model, preprocess, ... as trained),
     "standardization": {"mean": [a_x, omega_z], "std": [...]},
     "train_range": {"lo": [...], "hi": [...]},  # physical units, training targets
     "training": {epochs_run, best_epoch, val_loss, test_loss, zoh_val_loss, n_parameters, seed,
                  data: {log, logs, rows, frames, duration_s, windows}, wall_s, history: [[train, val], ...],
                  init: null | {path, best_epoch, val_loss, epochs_run, windows_per_epoch, data, init}}}
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np
import torch

from uav_agent.prediction.config import CHANNELS, LossConfig, PredictorConfig
from uav_agent.prediction.data import Dataset, Standardizer, Windows
from uav_agent.prediction.network import TCN, build_model

CHECKPOINT_FORMAT = "copa-tcn-predictor"
CHECKPOINT_VERSION = 1


def horizon_weights(horizon: int, gamma: float) -> torch.Tensor:
    """w_k = gamma^k / sum_j gamma^j, k = 0..H-1 (sums to one)."""
    w = gamma ** torch.arange(horizon, dtype=torch.float64)
    return (w / w.sum()).to(torch.float32)


def predictor_loss(y_hat: torch.Tensor, y: torch.Tensor, cfg: LossConfig) -> torch.Tensor:
    """The training objective (module docstring); y_hat, y (B, H, 2) standardized -> scalar."""
    H = y.shape[1]
    w = horizon_weights(H, cfg.gamma).to(y_hat.device)
    wmse = ((y_hat - y) ** 2).sum(dim=2).mul(w).sum(dim=1).mean()
    if H < 2 or cfg.smooth_weight == 0.0:
        return wmse
    smooth = ((y_hat[:, 1:] - y_hat[:, :-1]) ** 2).sum(dim=2).mean()
    return wmse + cfg.smooth_weight * smooth


@dataclass
class Tensors:
    """Standardized windows as float32 tensors: x (n, T, 2), y (n, H, 2)."""

    x: torch.Tensor
    y: torch.Tensor


def to_tensors(w: Windows, std: Standardizer) -> Tensors:
    return Tensors(torch.from_numpy(std.transform(w.x).astype(np.float32)),
                   torch.from_numpy(std.transform(w.y).astype(np.float32)))


def augment(x: torch.Tensor, y: torch.Tensor, std: Standardizer, cfg: PredictorConfig,
            gen: torch.Generator) -> tuple[torch.Tensor, torch.Tensor]:
    """Per-window, per-channel amplitude scaling of inputs and targets (physical units: y' = s y,
    so z' = s z + (s - 1) mean / std), then Gaussian noise on the inputs only."""
    a = cfg.augment
    if not a.enabled:
        return x, y
    B = x.shape[0]
    lo, hi = a.scale_range
    s = lo + (hi - lo) * torch.rand((B, 1, len(CHANNELS)), generator=gen)
    offset = torch.as_tensor(std.mean / std.std, dtype=torch.float32)
    x = s * x + (s - 1.0) * offset
    y = s * y + (s - 1.0) * offset
    if a.input_noise_sigma > 0.0:
        x = x + a.input_noise_sigma * torch.randn(x.shape, generator=gen)
    return x, y


@torch.no_grad()
def evaluate_loss(model: TCN, data: Tensors, cfg: PredictorConfig) -> float:
    """Mean loss over a split (eval mode, no augmentation)."""
    if data.x.shape[0] == 0:
        return math.nan
    was = model.training
    model.eval()
    total, n = 0.0, 0
    bs = cfg.train.eval_batch_size
    for i in range(0, data.x.shape[0], bs):
        xb, yb = data.x[i : i + bs], data.y[i : i + bs]
        total += float(predictor_loss(model(xb), yb, cfg.loss)) * xb.shape[0]
        n += xb.shape[0]
    model.train(was)
    return total / n


def zoh_loss(data: Tensors, cfg: PredictorConfig) -> float:
    """The loss of the zero-order hold (latest input frame repeated) on a split."""
    if data.x.shape[0] == 0:
        return math.nan
    y_hat = data.x[:, -1:, :].expand_as(data.y)
    return float(predictor_loss(y_hat, data.y, cfg.loss))


@dataclass
class TrainResult:
    model: TCN
    checkpoint: dict
    path: Path | None


def train(dataset: Dataset, cfg: PredictorConfig, out_dir: str | Path | None = None, epochs: int | None = None,
          device: str = "cpu", progress: bool = True, log: Callable[[str], None] = print,
          init: str | Path | None = None) -> TrainResult:
    """Train on ``dataset`` (``data.build_dataset``); write ``out_dir/model.pt`` (best weights)
    and ``out_dir/history.csv``. ``epochs`` overrides ``train.epochs`` (and the cosine span).

    ``init``: a checkpoint to start from (fine-tuning, e.g. the shipped simulation model on a
    robot's own logs): its weights, with the same network and window settings as ``cfg`` and its
    standardization (build the dataset with ``standardizer=init_standardizer(init)``); the new
    checkpoint's training range is the union of the old one and these data's."""
    tc = cfg.train
    n_epochs = int(epochs if epochs is not None else tc.epochs)
    if n_epochs < 1:
        raise ValueError("epochs must be >= 1")
    if tc.num_threads is not None:
        torch.set_num_threads(tc.num_threads)
    torch.manual_seed(tc.seed)
    np.random.seed(tc.seed)
    gen = torch.Generator().manual_seed(tc.seed)
    dev = torch.device(device)
    if dev.type == "cuda" and not torch.cuda.is_available():
        raise RuntimeError("--device cuda: no CUDA device is available to torch")

    std = dataset.standardizer
    tr, va, te = (to_tensors(w, std) for w in (dataset.train, dataset.val, dataset.test))
    model = build_model(cfg.model, cfg.window)
    train_range = dataset.train_range
    init_info = None
    if init is not None:
        model, train_range, init_info = _warm_start(init, cfg, std, train_range)
        log(f"starting from {init} (its best epoch {init_info['best_epoch']}, val loss {init_info['val_loss']:.4f})")
    model = model.to(dev)
    n_params = model.n_parameters()
    log(f"TCN: {n_params:,} parameters (channels {cfg.model.channels}, kernel {cfg.model.kernel_size}, "
        f"dilations {cfg.model.dilations}, receptive field {cfg.model.receptive_field} frames)")
    log(f"data: {dataset.info['log']}: {dataset.frames} frames; windows train {len(dataset.train)}, "
        f"val {len(dataset.val)}, test {len(dataset.test)}")
    opt = torch.optim.AdamW(model.parameters(), lr=tc.lr_max, weight_decay=tc.weight_decay)
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, T_max=n_epochs, eta_min=tc.lr_min)

    va_dev = Tensors(va.x[:: tc.val_stride].to(dev), va.y[:: tc.val_stride].to(dev))
    zoh_val = zoh_loss(va_dev, cfg)
    best = {"val": math.inf, "epoch": -1, "state": None}
    history: list[tuple[float, float, float]] = []
    n_train = tr.x.shape[0]
    per_epoch = n_train if tc.windows_per_epoch is None else min(tc.windows_per_epoch, n_train)
    init_val = evaluate_loss(model, va_dev, cfg)
    log(f"validation loss at initialization {init_val:.4f} "
        f"({'zero-order hold' if init is None else 'the initial checkpoint; zero-order hold'} {zoh_val:.4f})")
    t0 = time.perf_counter()
    bar = _Bar(n_epochs, progress)
    epochs_run = 0
    try:
        for epoch in range(n_epochs):
            model.train()
            perm = torch.randperm(n_train, generator=gen)[:per_epoch]
            total, count = 0.0, 0
            for i in range(0, per_epoch, tc.batch_size):
                idx = perm[i : i + tc.batch_size]
                xb, yb = augment(tr.x[idx], tr.y[idx], std, cfg, gen)
                xb, yb = xb.to(dev), yb.to(dev)
                loss = predictor_loss(model(xb), yb, cfg.loss)
                opt.zero_grad(set_to_none=True)
                loss.backward()
                opt.step()
                total += float(loss.detach()) * idx.shape[0]
                count += idx.shape[0]
            sched.step()
            train_loss = total / max(count, 1)
            val_loss = evaluate_loss(model, va_dev, cfg)
            lr = opt.param_groups[0]["lr"]
            history.append((train_loss, val_loss, lr))
            epochs_run = epoch + 1
            if val_loss < best["val"]:
                best = {"val": val_loss, "epoch": epoch + 1,
                        "state": {k: v.detach().to("cpu", torch.float32).clone() for k, v in model.state_dict().items()}}
            bar.update(epoch + 1, train_loss, val_loss, best["val"], lr)
            if out_dir is not None:
                _write_history(Path(out_dir), history)
            if epoch + 1 - best["epoch"] >= tc.patience:
                log(f"early stop at epoch {epoch + 1}: no better validation loss for {tc.patience} epochs")
                break
    except KeyboardInterrupt:
        log(f"interrupted after {epochs_run} epochs: keeping the best weights so far")
    finally:
        bar.close()
    wall = time.perf_counter() - t0
    if best["state"] is not None:
        model.load_state_dict(best["state"])
    model.to("cpu").eval()
    te_cpu = Tensors(te.x, te.y)
    test_loss = evaluate_loss(model, te_cpu, cfg)
    ckpt = make_checkpoint(model, cfg, std, train_range, {
        "init": init_info,
        "epochs_run": epochs_run,
        "epochs_planned": n_epochs,
        "best_epoch": best["epoch"],
        "val_loss": best["val"],
        "init_val_loss": init_val,
        "zoh_val_loss": zoh_val,
        "test_loss": test_loss,
        "zoh_test_loss": zoh_loss(te, cfg),
        "n_parameters": n_params,
        "seed": tc.seed,
        "windows_per_epoch": per_epoch,
        "val_stride": tc.val_stride,
        "device": device,
        "data": dataset.info,
        "wall_s": wall,
        "history": [[a, b] for a, b, _ in history],
    })
    path = None
    if out_dir is not None:
        path = save_checkpoint(ckpt, Path(out_dir) / "model.pt")
        export_deployment(path)
        log(f"best epoch {best['epoch']}: val loss {best['val']:.4f} (ZOH {zoh_val:.4f}); test loss "
            f"{test_loss:.4f} (ZOH {ckpt['training']['zoh_test_loss']:.4f}); wrote {path}")
    return TrainResult(model, ckpt, path)


def init_standardizer(path: str | Path) -> Standardizer:
    """The standardization a checkpoint was trained with (for ``build_dataset`` when fine-tuning)."""
    _, _, ckpt = load_checkpoint(path)
    return Standardizer.from_dict(ckpt["standardization"])


def _warm_start(path: str | Path, cfg: PredictorConfig, std: Standardizer, train_range):
    """(model with the checkpoint's weights, union of the training ranges, what it was)."""
    model, old_cfg, ckpt = load_checkpoint(path)
    for part in ("model", "window"):
        if getattr(old_cfg, part) != getattr(cfg, part):
            raise ValueError(f"{path}: its {part} settings differ from the config's; fine-tuning needs the same network "
                             f"({getattr(old_cfg, part)} vs {getattr(cfg, part)})")
    old_std = Standardizer.from_dict(ckpt["standardization"])
    if not (np.allclose(old_std.mean, std.mean) and np.allclose(old_std.std, std.std)):
        raise ValueError(f"{path}: the dataset's standardization is not the checkpoint's; build it with "
                         "standardizer=init_standardizer(path)")
    lo = np.minimum(np.asarray(ckpt["train_range"]["lo"]), train_range[0])
    hi = np.maximum(np.asarray(ckpt["train_range"]["hi"]), train_range[1])
    t = ckpt["training"]
    info = {"path": str(path), "best_epoch": t.get("best_epoch"), "val_loss": t.get("val_loss"),
            "epochs_run": t.get("epochs_run"), "windows_per_epoch": t.get("windows_per_epoch"),
            "data": t.get("data"), "init": t.get("init")}
    return model, (lo, hi), info


def _write_history(out: Path, history) -> None:
    out.mkdir(parents=True, exist_ok=True)
    with open(out / "history.csv", "w") as fh:
        fh.write("epoch,train_loss,val_loss,lr\n")
        for i, (a, b, lr) in enumerate(history, start=1):
            fh.write(f"{i},{a:.6f},{b:.6f},{lr:.3e}\n")


class _Bar:
    """rich progress bar with the losses (or nothing)."""

    def __init__(self, total: int, enabled: bool):
        self.p = None
        if not enabled:
            return
        from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn

        self.p = Progress(TextColumn("[bold]train"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(),
                          TextColumn("eta"), TimeRemainingColumn(), TextColumn("{task.fields[losses]}"))
        self.p.start()
        self.task = self.p.add_task("epochs", total=total, losses="")

    def update(self, epoch, train_loss, val_loss, best, lr) -> None:
        if self.p is not None:
            self.p.update(self.task, completed=epoch,
                          losses=f"train {train_loss:.4f} val {val_loss:.4f} best {best:.4f} lr {lr:.1e}")

    def close(self) -> None:
        if self.p is not None:
            self.p.stop()


# --------------------------------------------------------------------------------------------
# Checkpoint
# --------------------------------------------------------------------------------------------


def make_checkpoint(model: TCN, cfg: PredictorConfig, std: Standardizer, train_range, training: dict) -> dict:
    lo, hi = train_range
    return {
        "format": CHECKPOINT_FORMAT,
        "version": CHECKPOINT_VERSION,
        "state_dict": {k: v.detach().to("cpu", torch.float32).clone() for k, v in model.state_dict().items()},
        "config": cfg.model_dump(mode="json"),
        "standardization": std.as_dict(),
        "train_range": {"lo": [float(v) for v in lo], "hi": [float(v) for v in hi]},
        "training": _plain(training),
    }


def _plain(o):
    """JSON-like python values only (weights_only loading accepts them)."""
    if isinstance(o, dict):
        return {str(k): _plain(v) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
        return [_plain(v) for v in o]
    if isinstance(o, (np.generic,)):
        return o.item()
    return o


def save_checkpoint(ckpt: dict, path: str | Path) -> Path:
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    torch.save(ckpt, p)
    return p


def export_deployment(checkpoint: str | Path, out: str | Path | None = None) -> Path:
    """Write the torch-free deployment file (``deploy``) of a checkpoint; default: beside it (.npz)."""
    from uav_agent.prediction.deploy import save_deployment
    from uav_agent.prediction.network import export_numpy

    model, cfg, ckpt = load_checkpoint(checkpoint)
    out = Path(checkpoint).with_suffix(".npz") if out is None else Path(out)
    return save_deployment(out, export_numpy(model), cfg, ckpt["standardization"], ckpt["train_range"],
                           ckpt.get("training", {}), model.n_parameters())


class CheckpointError(ValueError):
    """A file that is not a predictor checkpoint of a known version."""


def load_checkpoint(path: str | Path) -> tuple[TCN, PredictorConfig, dict]:
    """(model in eval mode on CPU, the config it was trained with, the raw checkpoint dict)."""
    p = Path(path)
    if not p.exists():
        raise CheckpointError(f"{p}: no such checkpoint")
    try:
        ckpt = torch.load(p, map_location="cpu", weights_only=True)
    except Exception as err:  # noqa: BLE001 - any unpickling failure
        raise CheckpointError(f"{p}: not a readable torch checkpoint ({err})") from None
    if not isinstance(ckpt, dict) or ckpt.get("format") != CHECKPOINT_FORMAT:
        raise CheckpointError(f"{p}: not a {CHECKPOINT_FORMAT} checkpoint")
    if ckpt.get("version") != CHECKPOINT_VERSION:
        raise CheckpointError(f"{p}: checkpoint version {ckpt.get('version')} (expected {CHECKPOINT_VERSION})")
    cfg = PredictorConfig.model_validate(ckpt["config"])
    model = build_model(cfg.model, cfg.window)
    model.load_state_dict(ckpt["state_dict"])
    model.eval()
    return model, cfg, ckpt
