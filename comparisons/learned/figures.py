"""The loss-curve figure of a training run (per-epoch loss terms and validation error), as PNG and PDF."""

from __future__ import annotations

import math
import os
from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.ticker import MaxNLocator

from handeye_opt.atomic import atomic_write

from .checkpoint import TrainedModel


def loss_curve_figure(model: TrainedModel) -> Figure:
    """The per-epoch loss terms (log axis) and validation error, one marker per epoch.

    A weighted loss term that is 0 in every epoch has nothing to draw on the log axis: the legend names it.
    """
    h, cfg = model.history, model.config
    c1, c2, c3 = cfg.loss_weights
    epochs = np.arange(1, len(h["loss"]) + 1)
    fig = Figure(figsize=(9.0, 3.6), layout="constrained")
    FigureCanvasAgg(fig)
    ax_loss, ax_val = fig.subplots(1, 2)
    ax_loss.semilogy(epochs, h["loss"], "ko-", ms=3, lw=2, label="loss")
    diff_label = f"{c3:g} L_diff" if cfg.per_frame else f"{c3:g} L_diff (not in loss)"
    terms = (
        (c1 * np.asarray(h["z"]), f"{c1:g} L_z", "-"),
        (c2 * np.asarray(h["proj"]), f"{c2:g} L_proj", "-"),
        (c3 * np.asarray(h["diff"]), diff_label, "-" if cfg.per_frame else "--"),
    )
    for values, label, ls in terms:
        if np.any(values > 0):
            ax_loss.semilogy(epochs, values, ls=ls, marker="o", ms=3, label=label)
        else:
            ax_loss.plot([], [], ls=ls, marker="o", ms=3, label=f"{label} = 0 (not drawn)")
    ax_loss.set_xlabel("epoch")
    ax_loss.set_ylabel("training loss (mean per step)")
    ax_loss.set_title(f"{cfg.method}: loss terms")
    ax_loss.legend(fontsize="small")
    ax_val.plot(epochs, h["val_px"], "o-", label=cfg.method)
    if math.isfinite(h.get("val_px_nominal", float("nan"))):
        ax_val.axhline(h["val_px_nominal"], color="grey", ls="--", label="nominal hand-eye")
    ax_val.set_xlabel("epoch")
    ax_val.set_ylabel("validation reprojection error (px)")
    ax_val.set_title("validation")
    ax_val.legend(fontsize="small")
    for ax in (ax_loss, ax_val):
        ax.xaxis.set_major_locator(MaxNLocator(integer=True, min_n_ticks=1))  # whole epochs, also for one
    return fig


FIGURE_SUFFIXES = (".png", ".pdf")
"""The loss curve's files: ``<path>.png`` and ``<path>.pdf``."""


def save_loss_curve(model: TrainedModel, path: str | os.PathLike) -> tuple[Path, Path]:
    """Draw :func:`loss_curve_figure`; write ``<path>.png`` and ``<path>.pdf`` atomically.

    ``path`` is the file name without suffix (e.g. ``model-loss``). Returns the two paths.
    """
    fig = loss_curve_figure(model)
    out = []
    for suffix in FIGURE_SUFFIXES:
        target = Path(f"{os.fspath(path)}{suffix}")
        with atomic_write(target, suffix=suffix) as tmp:
            fig.savefig(tmp, format=suffix[1:], dpi=150)
        out.append(target)
    return out[0], out[1]
