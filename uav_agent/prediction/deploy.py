"""The TCN's deployment file (``.npz``): what the robot loads, without torch.

A training checkpoint (``model.pt``, torch) holds the weights for training and fine-tuning; the
deployment file holds the same network as the float32 numpy arrays ``fast.NumpyTCN`` runs, the
config it was trained with, its standardization, its training range and its training record.
``copa predictor train`` writes both; ``copa predictor export`` turns a checkpoint into one.

Layout (``numpy.savez_compressed``, read with ``allow_pickle=False``)::

    format, version                 scalars naming this layout
    meta                            JSON: config, standardization, train_range, training,
                                    n_parameters, horizon, n_blocks, has_downsample[i]
    b{i}_{w1,b1,w2,b2[,wd,bd]}      block i's tap-major weights
    p{i}_{idx1,idx2,idx_short}      block i's pruned evaluation plan
    wh, bh, wo, bo                  the MLP head
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from uav_agent.prediction.config import PredictorConfig

DEPLOY_FORMAT = "copa-tcn-numpy"
DEPLOY_VERSION = 1
_BLOCK_KEYS = ("w1", "b1", "w2", "b2")
_PLAN_KEYS = ("idx1", "idx2", "idx_short")


class DeploymentError(ValueError):
    """A deployment file is missing, unreadable or not of this format (the reason is in the message)."""


@dataclass(frozen=True)
class Deployment:
    """A loaded deployment file: ``weights`` for ``fast.NumpyTCN``, the training ``cfg``,
    ``standardization`` {mean, std}, ``train_range`` {lo, hi} (physical units), ``training``
    (the checkpoint's record), ``n_parameters``."""

    weights: dict
    cfg: PredictorConfig
    standardization: dict
    train_range: dict
    training: dict
    n_parameters: int


def save_deployment(path: str | Path, weights: dict, cfg: PredictorConfig, standardization: dict,
                    train_range: dict, training: dict, n_parameters: int) -> Path:
    """Write ``weights`` (``network.export_numpy``'s dict) and the metadata to ``path`` (.npz)."""
    arrays: dict[str, np.ndarray] = {}
    has_down = []
    for i, (blk, plan) in enumerate(zip(weights["blocks"], weights["plan"])):
        for k in _BLOCK_KEYS:
            arrays[f"b{i}_{k}"] = np.asarray(blk[k], dtype=np.float32)
        has_down.append(blk["wd"] is not None)
        if blk["wd"] is not None:
            arrays[f"b{i}_wd"] = np.asarray(blk["wd"], dtype=np.float32)
            arrays[f"b{i}_bd"] = np.asarray(blk["bd"], dtype=np.float32)
        for k in _PLAN_KEYS:
            arrays[f"p{i}_{k}"] = np.asarray(plan[k], dtype=np.int64)
    for k in ("wh", "bh", "wo", "bo"):
        arrays[k] = np.asarray(weights[k], dtype=np.float32)
    meta = {
        "config": cfg.model_dump(mode="json"),
        "standardization": standardization,
        "train_range": train_range,
        "training": training,
        "n_parameters": int(n_parameters),
        "horizon": int(weights["horizon"]),
        "n_blocks": len(weights["blocks"]),
        "has_downsample": has_down,
    }
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    with open(p, "wb") as fh:
        np.savez_compressed(fh, format=np.array(DEPLOY_FORMAT), version=np.array(DEPLOY_VERSION),
                            meta=np.array(json.dumps(meta, default=_json_default)), **arrays)
    return p


def _json_default(obj):
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, (np.floating, np.integer)):
        return obj.item()
    raise TypeError(f"not JSON serializable: {type(obj).__name__}")


def load_deployment(path: str | Path) -> Deployment:
    """Read a deployment file; raise ``DeploymentError`` naming the file when it is not one."""
    p = Path(path)
    if not p.is_file():
        raise DeploymentError(f"{p}: no such deployment file")
    try:
        with np.load(p, allow_pickle=False) as z:
            if str(z["format"]) != DEPLOY_FORMAT:
                raise DeploymentError(f"{p}: not a {DEPLOY_FORMAT} file")
            if int(z["version"]) != DEPLOY_VERSION:
                raise DeploymentError(f"{p}: version {int(z['version'])} (expected {DEPLOY_VERSION})")
            meta = json.loads(str(z["meta"]))
            blocks, plan = [], []
            for i in range(int(meta["n_blocks"])):
                blk = {k: z[f"b{i}_{k}"] for k in _BLOCK_KEYS}
                down = meta["has_downsample"][i]
                blk["wd"] = z[f"b{i}_wd"] if down else None
                blk["bd"] = z[f"b{i}_bd"] if down else None
                blocks.append(blk)
                plan.append({k: z[f"p{i}_{k}"] for k in _PLAN_KEYS})
            weights = {"blocks": blocks, "plan": plan, "horizon": int(meta["horizon"]),
                       **{k: z[k] for k in ("wh", "bh", "wo", "bo")}}
    except DeploymentError:
        raise
    except Exception as err:  # noqa: BLE001 - zip/npz/JSON/key errors all mean "not a deployment file"
        raise DeploymentError(f"{p}: not a readable deployment file ({type(err).__name__}: {err})") from None
    return Deployment(weights, PredictorConfig.model_validate(meta["config"]), meta["standardization"],
                      meta["train_range"], meta.get("training", {}), int(meta["n_parameters"]))
