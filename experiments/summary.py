"""Aggregation of trial rows into the experiments' summaries, and their file outputs."""

from __future__ import annotations

import csv
import json
import math
import os
import shlex
import subprocess
import sys
from pathlib import Path

import numpy as np

SCALAR_SKIP = ("uv", "series", "status_counts", "path")
GIT_TIMEOUT_S = 5.0


def _git(*args: str) -> str | None:
    from common.config import REPO_ROOT

    try:
        r = subprocess.run(["git", "-C", str(REPO_ROOT), *args], capture_output=True, text=True,
                           timeout=GIT_TIMEOUT_S, env={**os.environ, "GIT_OPTIONAL_LOCKS": "0"})
    except (OSError, subprocess.SubprocessError):
        return None
    return r.stdout if r.returncode == 0 else None


def git_commit() -> tuple[str | None, bool | None]:
    """(HEAD's sha, whether tracked files differ from it) of the checkout this code runs from;
    (None, None) when it is not a git checkout (an installed package) or git is missing."""
    from common.config import REPO_ROOT

    top = _git("rev-parse", "--show-toplevel")
    if top is None or Path(top.strip()).resolve() != REPO_ROOT.resolve():
        return None, None
    sha = _git("rev-parse", "HEAD")
    status = _git("status", "--porcelain", "--untracked-files=no")
    if sha is None:
        return None, None
    return sha.strip(), (None if status is None else bool(status.strip()))


def provenance(args=None) -> dict:
    """What a summary records about how it was made: the commit (``git_commit``: sha and dirty
    flag, else null) and the command line (``args.argv``, set by ``experiments.cli.main``)."""
    argv = list(getattr(args, "argv", None) or sys.argv[1:])
    sha, dirty = git_commit()
    return {"commit": sha, "dirty": dirty, "argv": argv, "command": "copa " + shlex.join(argv)}


def provenance_line(prov: dict | None) -> str:
    """The reports' line on how the results were made (a ``provenance`` dict)."""
    if not prov:
        return "Made at: not recorded."
    commit = (f"`{prov['commit'][:12]}`" + (" (with uncommitted changes)" if prov.get("dirty") else "")
              if prov.get("commit") else "unknown (not a git checkout)")
    return f"Made at commit {commit} by `{prov.get('command', '')}`."


def _finite_mean(vals) -> float:
    a = np.asarray([v for v in vals if v is not None and math.isfinite(v)], dtype=float)
    return float(a.mean()) if a.size else float("nan")


def method_summary(rows: list[dict]) -> dict:
    """The compare experiment's per-method entry. RMSE excludes Out-of-Range trials (as the paper);
    image distances pool every visible frame of every trial (as the scatter figure)."""
    outcomes = [r["outcome"] for r in rows]
    uv = [r["uv"] for r in rows if "uv" in r and len(r["uv"])]
    d = np.hypot(*np.concatenate(uv).T) if uv else np.array([])
    return {
        "trials": len(rows),
        "successes": outcomes.count("success"),
        "out_of_fov": outcomes.count("out_of_fov"),
        "out_of_range": outcomes.count("out_of_range"),
        "failed": outcomes.count("failed"),
        "rmse_mean_m": _finite_mean(r["rmse_m"] for r in rows if r["outcome"] != "out_of_range"),
        "visibility_rate": _finite_mean(r["visibility_rate"] for r in rows),
        "median_image_distance_px": float(np.median(d)) if d.size else float("nan"),
        "mean_image_distance_px": float(d.mean()) if d.size else float("nan"),
        "controller_ms_p50": _finite_mean(r["controller_ms_p50"] for r in rows),
        "estimate_rmse_m": _finite_mean(r.get("estimate_rmse_m") for r in rows),
    }


def write_json(path: Path, obj) -> None:
    def clean(o):
        if isinstance(o, float) and not math.isfinite(o):
            return None
        if isinstance(o, dict):
            return {k: clean(v) for k, v in o.items()}
        if isinstance(o, (list, tuple)):
            return [clean(v) for v in o]
        if isinstance(o, np.generic):
            return clean(o.item())
        return o

    path.write_text(json.dumps(clean(obj), indent=2) + "\n")


def write_rows_csv(path: Path, rows: list[dict]) -> None:
    cols = [k for k in rows[0] if k not in SCALAR_SKIP] if rows else []
    with open(path, "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=cols, extrasaction="ignore")
        w.writeheader()
        for r in rows:
            w.writerow({k: r.get(k) for k in cols})


def fmt(v, spec: str = ".2f", none: str = "---") -> str:
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return none
    return format(v, spec)
