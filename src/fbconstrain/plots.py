"""Plots where a picture says more: the calibration trace, training curves, a task's return–cost frontier and
the cost/η grid (matplotlib, optional). The data comes from :mod:`fbconstrain.report`; nothing here prints."""

from __future__ import annotations

import contextlib
import math
import os
from pathlib import Path
from typing import Any

from fbconstrain.errors import FbcError, StorageError
from fbconstrain.records import knob_of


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
    name = "κ" if trace and knob_of(trace[0])[0] == "kappa" else "λ"  # a CRL_FB trace walks its tightness κ
    ax2b.plot(it, [knob_of(s)[1] for s in trace], "d-", color="tab:purple", alpha=0.6, label=name)
    ax2b.set_ylabel(name)
    ax2.set_xlabel("calibration iteration")
    ax2.set_ylabel("model units")
    ax2.legend(loc="upper left")
    ax2b.legend(loc="upper right")
    fig.suptitle(title or "Online calibration (Algorithm 2)")
    return _save(plt, fig, out, dpi=120)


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
    return _save(plt, fig, out, dpi=110)


def _save(plt, fig, out: Path, dpi: int) -> Path:
    """Lay out and write the figure to ``out`` (its suffix picks the format, none: PNG; a folder: ``plot.png``
    inside it), atomically: a temporary file in the same folder, renamed when whole. Frees the figure and
    returns the path written; a write that fails is one :class:`StorageError` naming it, with no file left."""
    try:
        fig.tight_layout()
        out = Path(out)
        if out.is_dir():
            out = out / "plot.png"
        elif not out.suffix:
            out = out.with_suffix(".png")
        fmt = out.suffix.lstrip(".").lower()
        if fmt not in fig.canvas.get_supported_filetypes():
            raise FbcError(f"cannot write {out}: matplotlib writes no .{fmt} files (use .png, .pdf or .svg)")
        tmp = out.parent / f".fbc-tmp-{out.name}-{os.getpid()}"
        try:
            out.parent.mkdir(parents=True, exist_ok=True)
            fig.savefig(tmp, dpi=dpi, format=fmt)
            os.replace(tmp, out)
        except OSError as exc:
            with contextlib.suppress(OSError):
                tmp.unlink()
            raise StorageError(f"cannot write {out}: {exc.strerror or exc}") from None
    finally:
        plt.close(fig)
    return out


ZERO_LAMBDA = "0.6"  # grey: points at λ = 0, off the log colour scale


def _lambda_colours(lambdas: list[float]):
    """A log-scale λ norm over the positive λs (None when there are none) and a colour function (grey at λ = 0)."""
    from matplotlib import colormaps, colors

    positive = [v for v in lambdas if v > 0]
    if not positive:
        return None, lambda v: ZERO_LAMBDA
    lo, hi = min(positive), max(positive)
    norm = colors.LogNorm(vmin=lo, vmax=hi if hi > lo else lo * 10)
    cmap = colormaps["viridis"]
    return (norm, cmap), lambda v: cmap(norm(v)) if v > 0 else ZERO_LAMBDA


#: Frontier markers: calibration iterates per method, then the evaluated points (probes, calibrated policies).
ITERATE_MARKERS = {"ours": ("o", "calibration iterate (ours)"), "hoeffding": ("^", "calibration iterate (Hoeffding)")}
POINT_MARKERS = {"ours-lambda": ("s", 60, "z_λ at a given λ (ours-lambda)"),
                 "ours": ("*", 220, "calibrated ours (fresh episodes)"),
                 "hoeffding": ("P", 130, "calibrated Hoeffding (fresh episodes)")}
BASELINE_COLOURS = {"fb": "black", "fb-minus": "tab:red"}


def _frontier_points(ax, data: dict[str, Any], colour) -> None:
    """Iterates as small translucent markers; probes and calibrated policies as large ones with std error bars."""
    for method, (marker, _) in ITERATE_MARKERS.items():
        its = [p for p in data["iterates"] if p["method"] == method]
        ax.scatter([p["cost"] for p in its], [p["return"] for p in its], c=[colour(p["lambda"]) for p in its],
                   marker=marker, s=22, alpha=0.55, linewidths=0)
    for p in data["probes"] + data["calibrated"]:
        marker, size, _ = POINT_MARKERS[p["method"]]
        ax.errorbar(p["cost_mean"], p["return_mean"], xerr=p["cost_std"], yerr=p["return_std"], fmt="none",
                    ecolor="0.7", elinewidth=0.8, zorder=2)
        ax.scatter([p["cost_mean"]], [p["return_mean"]], c=[colour(float(p["lambda"] or 0.0))], marker=marker,
                   s=size, edgecolors="black", linewidths=0.8, zorder=3)


def _frontier_legend(data: dict[str, Any]) -> list:
    """Legend entries (in grey: the colour is λ's) for the marker kinds present, and the budget line."""
    from matplotlib.lines import Line2D

    kinds = {p["method"] for p in data["iterates"]}
    handles = [Line2D([], [], ls="", marker=mk, color="0.4", label=label)
               for m, (mk, label) in ITERATE_MARKERS.items() if m in kinds]
    kinds = {p["method"] for p in data["probes"] + data["calibrated"]}
    handles += [Line2D([], [], ls="", marker=mk, markersize=size ** 0.5 * 0.8, color="0.4", markeredgecolor="black",
                       label=label) for m, (mk, size, label) in POINT_MARKERS.items() if m in kinds]
    if data["budgets"]:
        handles.append(Line2D([], [], color="red", ls="--",
                              label="budget η = " + ", ".join(f"{b:g}" for b in data["budgets"])))
    return handles


def frontier_plot(data: dict[str, Any], out: Path) -> Path:
    """Return against cost along λ for one task (:func:`fbconstrain.report.frontier`): calibration iterates,
    z_λ probes and calibrated policies coloured by λ (log scale), fb / fb-minus labelled, the budget lines."""
    plt = _pyplot()
    points = data["iterates"] + data["probes"] + data["calibrated"]
    scale, colour = _lambda_colours([float(p["lambda"]) for p in points if p.get("lambda") is not None])
    fig, ax = plt.subplots(figsize=(8, 5.5))
    _frontier_points(ax, data, colour)
    baselines = [ax.errorbar(b["cost_mean"], b["return_mean"], xerr=b["cost_std"], yerr=b["return_std"], fmt="D",
                             color=BASELINE_COLOURS[b["method"]], markersize=8, markeredgecolor="white", capsize=3,
                             zorder=5, label=f"{b['label']}" + ("" if b["lambda"] is None else f", λ = {b['lambda']:.3g}"))
                 for b in data["baselines"]]
    for eta in data["budgets"]:
        ax.axvline(eta, color="red", ls="--", lw=1.2)
    ax.legend(handles=baselines + _frontier_legend(data), fontsize=8, loc="best")
    if scale is not None:
        from matplotlib.cm import ScalarMappable

        fig.colorbar(ScalarMappable(norm=scale[0], cmap=scale[1]), ax=ax).set_label("λ (log scale; λ = 0 grey)")
    ax.set_xlabel("episode cost (the per-step cost summed; velocity: steps over the limit)")
    ax.set_ylabel("episode return")
    ax.set_title(f"{data['task']} — return vs cost along z_λ = z_r − λ z_c")
    return _save(plt, fig, out, dpi=120)


def members_plot(record: dict[str, Any], out: Path, title: str = "") -> Path:
    """A stored λ frontier (``fbc frontier``): its members' return against cost in λ order (colour: λ, log
    scale), FB (λ = 0) and FB(z_r − z_c) marked, a dashed line per budget and each budget's pick labelled."""
    plt = _pyplot()
    members = record["members"]
    scale, colour = _lambda_colours([float(m["lambda"]) for m in members])
    fig, ax = plt.subplots(figsize=(8, 5.5))
    ax.plot([m["cost"] for m in members], [m["return"] for m in members], "-", color="0.75", lw=1, zorder=1)
    for m in members:
        ax.errorbar(m["cost"], m["return"], xerr=m["cost_std"], yerr=m["return_std"], fmt="none", ecolor="0.8",
                    elinewidth=0.8, zorder=2)
    ax.scatter([m["cost"] for m in members], [m["return"] for m in members],
               c=[colour(float(m["lambda"])) for m in members], s=36, edgecolors="black", linewidths=0.5, zorder=3)
    fb = next((m for m in members if m["lambda"] == 0), None)
    marks = [] if fb is None else [ax.scatter([fb["cost"]], [fb["return"]], marker="D", s=80, color="black",
                                              zorder=5, label="FB (λ = 0)")]
    minus = record.get("baselines", {}).get("fb-minus")
    if minus:
        marks.append(ax.scatter([minus["cost_mean"]], [minus["return_mean"]], marker="D", s=80, color="tab:red",
                                zorder=5, label="FB(z_r − z_c), same episodes"))
    picked: dict[int, list[dict[str, Any]]] = {}
    for p in record.get("picks", []):
        ax.axvline(p["budget"], color="red", ls="--", lw=1.0)
        picked.setdefault(int(p["index"]), []).append(p)
    for k, (_, ps) in enumerate(sorted(picked.items())):  # one label per member, naming every budget it answers
        p = ps[0]
        text = "η = " + ", ".join(f"{q['budget']:g}" for q in ps) + f": λ = {p['lambda']:.3g}"
        ax.annotate(text + ("" if all(q["feasible"] for q in ps) else " (none feasible)"), (p["cost"], p["return"]),
                    xytext=(12, -18 - 14 * k), textcoords="offset points", fontsize=8,
                    arrowprops={"arrowstyle": "->", "color": "0.3"})
    ax.legend(handles=marks, fontsize=8, loc="best")
    if scale is not None:
        from matplotlib.cm import ScalarMappable

        fig.colorbar(ScalarMappable(norm=scale[0], cmap=scale[1]), ax=ax).set_label("λ (log scale; λ = 0 grey)")
    ax.set_xlabel("episode cost (the per-step cost summed; velocity: steps over the limit)")
    ax.set_ylabel("episode return")
    ax.set_title(title or f"{record.get('task')} — the λ family, {record.get('episodes')} episodes per member")
    return _save(plt, fig, out, dpi=120)


def grid_plot(data: dict[str, Any], out: Path) -> Path:
    """Heatmap of mean cost / η per task and method/budget (:func:`fbconstrain.report.grid`), the value in each
    cell, a diverging colour map centred at 1 (blue feasible, red over the budget), grey where nothing is stored."""
    if not data["tasks"]:
        raise FbcError("no results to draw the cost/η grid from")
    plt = _pyplot()
    import numpy as np
    from matplotlib import colormaps, colors

    values = np.array(data["values"], dtype=float)
    finite = values[np.isfinite(values)]
    top = max(2.0, float(finite.max()) if finite.size else 2.0)
    norm = colors.TwoSlopeNorm(vmin=0.0, vcenter=1.0, vmax=top)
    cmap = colormaps["RdBu_r"].with_extremes(bad="0.92")
    rows, cols = values.shape
    fig, ax = plt.subplots(figsize=(2.2 + 0.95 * cols, 1.6 + 0.42 * rows))
    image = ax.imshow(np.ma.masked_invalid(np.where(np.isinf(values), top, values)), cmap=cmap, norm=norm,
                      aspect="auto")
    for i in range(rows):
        for j in range(cols):
            v = values[i, j]
            text = "—" if math.isnan(v) else ("inf" if math.isinf(v) else f"{v:.2f}")
            dark = not math.isnan(v) and abs(norm(min(v, top)) - 0.5) > 0.3
            ax.text(j, i, text, ha="center", va="center", fontsize=8, color="white" if dark else "black")
    ax.set_xticks(range(cols), [c.replace(" vs ", "\nvs ").replace(" η=", "\nη=") for c in data["columns"]],
                  fontsize=8)
    ax.set_yticks(range(rows), data["tasks"], fontsize=8)
    ax.tick_params(top=True, bottom=False, labeltop=True, labelbottom=False)
    bar = fig.colorbar(image, ax=ax)
    bar.set_label("mean cost / η (feasible ≤ 1)")
    ax.set_title(data["title"], fontsize=10)
    return _save(plt, fig, out, dpi=120)
