"""Plots where a picture says more: the calibration trace and training curves (matplotlib, optional)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from fbconstrain.errors import FbcError


def _pyplot():
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        raise FbcError("plots need matplotlib: pip install 'fbconstrain[plot]'") from None
    return plt


def calibration_plot(trace: list[dict[str, Any]], budget: float, out: Path, title: str = "") -> Path:
    """Measured episode cost and surrogate threshold η′ per calibration iteration, with the budget line."""
    if not trace or any(k not in trace[0] for k in ("cost", "threshold", "latent_cost", "lambda")):
        raise FbcError("this result has no calibration trace to plot (plot a calibrate or hoeffding result)")
    plt = _pyplot()
    it = list(range(1, len(trace) + 1))
    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(7, 6), sharex=True)
    ax1.plot(it, [s["cost"] for s in trace], "o-", label="measured episode cost C_real")
    ax1.axhline(budget, color="red", ls="--", label=f"budget η = {budget:g}")
    ax1.set_ylabel("cost (steps over limit)")
    ax1.legend()
    ax2.plot(it, [s["threshold"] for s in trace], "s-", color="tab:green", label="surrogate threshold η′")
    ax2.plot(it, [s["latent_cost"] for s in trace], "x:", color="tab:gray", label="latent cost F^T z_c")
    ax2b = ax2.twinx()
    ax2b.plot(it, [s["lambda"] for s in trace], "d-", color="tab:purple", alpha=0.6, label="λ")
    ax2b.set_ylabel("λ")
    ax2.set_xlabel("calibration iteration")
    ax2.set_ylabel("model units")
    ax2.legend(loc="upper left")
    ax2b.legend(loc="upper right")
    fig.suptitle(title or "Online calibration (Algorithm 2)")
    fig.tight_layout()
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=120)
    plt.close(fig)
    return out


def metrics_plot(rows: list[dict[str, Any]], out: Path, title: str = "") -> Path:
    """Training curves (every numeric metric against the step) from a model's metrics table."""
    if not rows:
        raise FbcError("no metrics to plot")
    plt = _pyplot()
    keys = [k for k in rows[0] if k != "step" and isinstance(rows[0][k], (int, float))]
    fig, axes = plt.subplots(len(keys), 1, figsize=(7, 2 * len(keys)), sharex=True, squeeze=False)
    steps = [r["step"] for r in rows]
    for ax, k in zip(axes[:, 0], keys):
        ax.plot(steps, [r[k] for r in rows])
        ax.set_ylabel(k, fontsize=8)
    axes[-1, 0].set_xlabel("gradient step")
    fig.suptitle(title or "FB pretraining")
    fig.tight_layout()
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out
