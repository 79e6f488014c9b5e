"""``copa predictor eval``'s outputs: ``summary.json`` and the E_c(h) figure ``ec.png``.

The numbers are computed by ``uav_agent.prediction.evaluate.evaluate_logs`` (the agent side);
this module writes them (experiments side: matplotlib).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from uav_agent.prediction.config import PredictorConfig
from uav_agent.prediction.evaluate import evaluate_logs


def run_eval(log_paths, out: str | Path, model_path=None, cfg: PredictorConfig | None = None,
             bootstrap: int | None = None, args=None) -> dict:
    """Evaluate; write ``out/summary.json`` (with the commit and command line of ``args``,
    ``experiments.summary.provenance``) and ``out/ec.png``; return the summary."""
    from experiments.summary import provenance, write_json

    if isinstance(log_paths, (str, Path)):
        log_paths = [log_paths]
    summary = evaluate_logs(log_paths, model_path, cfg, bootstrap)
    summary["provenance"] = provenance(args)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    write_json(out / "summary.json", summary)
    plot_ec(summary, out / "ec.png")
    return summary


def plot_ec(summary: dict, path: Path) -> Path:
    """E_c(h) of TCN and ZOH with their bootstrap bands (the paper's Fig. real-world (b))."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    h = np.asarray(summary["horizons_s"])
    fig, ax = plt.subplots(figsize=(5.0, 3.4), constrained_layout=True)
    for key, color, label in (("zoh", "tab:blue", "ZOH"), ("tcn", "tab:red", "TCN")):
        ci = np.asarray(summary[f"{key}_ci95"])
        ax.plot(h, summary[key], color=color, label=label, lw=1.8)
        ax.fill_between(h, ci[:, 0], ci[:, 1], color=color, alpha=0.2, lw=0)
    if summary.get("held_command"):
        ax.plot(h, summary["held_command"]["ec"], color="0.4", ls="--", lw=1.2,
                label="held-command reference (sim truth)")
    ax.set_xlabel("prediction lead time h (s)")
    ax.set_ylabel(r"$E_c(h)$")
    red = summary["reduction_at_2s"]
    ax.set_title(f"combined normalized error; TCN {100 * red:.1f} % lower at 2 s", fontsize=9)
    ax.grid(alpha=0.3)
    ax.legend()
    fig.savefig(path, dpi=150)
    plt.close(fig)
    return path
