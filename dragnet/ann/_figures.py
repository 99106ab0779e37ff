"""Figures of a model's accuracy: parity plot, training curve, relative error by d/D band.

matplotlib is driven through its object API on an Agg canvas created per figure (no pyplot,
no global backend switch): importing or calling these functions changes no global state.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

import numpy as np

from dragnet._io import save_figure

from ._evaluate import BAND_EDGES, PREDICTORS, SetEvaluation, relative_error

__all__ = ["plot_parity", "plot_training_curve", "plot_band_errors"]

_LABELS = {"network": "network", "cgm_v": "CGM-V", "cgm_s": "CGM-S"}
_COLORS = {"network": "tab:blue", "cgm_v": "tab:orange", "cgm_s": "tab:green"}


def _figure(width=5.5, height=4.5):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width, height), dpi=120)
    FigureCanvasAgg(fig)
    return fig


def _save(fig, path) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.tight_layout()
    return save_figure(fig, path)


def plot_parity(s: SetEvaluation, path, title: str | None = None) -> Path:
    """Predicted vs FEM drag share (log-log) for the network, CGM-V and CGM-S on one set."""
    fig = _figure()
    ax = fig.add_subplot(1, 1, 1)
    y = s.y_true
    allv = np.concatenate([y] + [np.asarray(s.predictions[p]) for p in PREDICTORS])
    log = bool(np.all(allv > 0))
    for p in ("cgm_v", "cgm_s", "network"):
        m = s.metrics[p]
        ax.scatter(
            y,
            s.predictions[p],
            s=10,
            alpha=0.7,
            color=_COLORS[p],
            label=f"{_LABELS[p]} (R² {m.r2:.4f}, RMSE {m.rmse:.2e})",
        )
    lo, hi = float(np.min(allv)), float(np.max(allv))
    ax.plot([lo, hi], [lo, hi], "k--", lw=1, label="1:1")
    if log:
        ax.set_xscale("log")
        ax.set_yscale("log")
    ax.set_xlabel("FEM drag  $F_y / (\\Delta P L^2)$")
    ax.set_ylabel("predicted drag share")
    ax.set_title(title or f"parity: {s.name} set (n = {s.n})")
    ax.legend(fontsize=7, loc="upper left")
    ax.grid(True, which="both", alpha=0.3)
    return _save(fig, path)


def plot_training_curve(history: Mapping[str, np.ndarray], best_epoch: int, path) -> Path:
    """MSE per epoch (train, validation, test; log scale) with the best epoch marked."""
    fig = _figure(6.0, 4.0)
    ax = fig.add_subplot(1, 1, 1)
    ep = np.asarray(history["epoch"])
    for key, color in (("train", "tab:blue"), ("val", "tab:green"), ("test", "tab:red")):
        v = np.asarray(history.get(key, np.full(ep.shape, np.nan)))
        if np.any(np.isfinite(v) & (v > 0)):
            ax.semilogy(ep, v, color=color, lw=1.2, label={"val": "validation"}.get(key, key))
    if 0 <= best_epoch <= ep.max(initial=0):
        val = np.asarray(history.get("val", [np.nan] * len(ep)))
        i = int(np.searchsorted(ep, best_epoch))
        bv = float(val[i]) if i < len(val) else float("nan")
        ax.axvline(best_epoch, color="k", ls=":", lw=1)
        label = f"best epoch {best_epoch}" + (f" (val MSE {bv:.2e})" if np.isfinite(bv) else "")
        ax.plot([best_epoch], [bv], "ko", ms=5, label=label)
    ax.set_yscale("log")
    ax.set_xlabel("epoch")
    ax.set_ylabel("MSE")
    ax.set_title(f"Levenberg–Marquardt training ({int(ep.max(initial=0))} epochs)")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    return _save(fig, path)


def plot_band_errors(s: SetEvaluation, path, edges=BAND_EDGES) -> Path:
    """Box plots of the relative error per d/D band, network beside CGM-V and CGM-S."""
    e = np.asarray(edges, dtype=np.float64)
    idx = np.clip(np.searchsorted(e, s.d_over_D, side="right") - 1, 0, len(e) - 2)
    bands = [k for k in range(len(e) - 1) if np.any(idx == k)]
    fig = _figure(max(5.0, 1.6 * len(bands) + 2.0), 4.2)
    ax = fig.add_subplot(1, 1, 1)
    width = 0.25
    for j, p in enumerate(PREDICTORS):
        rel = relative_error(s.y_true, s.predictions[p])
        data = [np.maximum(rel[idx == k], 1e-12) for k in bands]
        pos = np.arange(len(bands)) + (j - 1) * width
        bp = ax.boxplot(data, positions=pos, widths=width * 0.9, patch_artist=True, sym=".")
        for box in bp["boxes"]:
            box.set_facecolor(_COLORS[p])
            box.set_alpha(0.6)
        ax.plot([], [], "s", color=_COLORS[p], label=_LABELS[p])
    ax.axhline(0.02, color="k", ls=":", lw=1, label="2 %")
    ax.set_yscale("log")
    ax.set_xticks(np.arange(len(bands)))
    ax.set_xticklabels(
        [f"[{e[k]:.3g}, {e[k + 1]:.3g})\nn={int(np.sum(idx == k))}" for k in bands], fontsize=8
    )
    ax.set_xlabel("d/D band")
    ax.set_ylabel("relative error |pred − FEM| / FEM")
    ax.set_title(f"relative error by size ratio: {s.name} set")
    ax.grid(True, axis="y", which="both", alpha=0.3)
    ax.legend(fontsize=8)
    return _save(fig, path)
