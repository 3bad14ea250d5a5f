"""Figures in the paper's form: reward curves (Figs. 5-7) and CPG signals (Figs. 2-3).

Reward curves show the rolling mean of the best fitness per generation; with several
seeds, the mean over seeds and its 95% confidence interval (Student t over seeds).

Figures are ``matplotlib.figure.Figure`` objects made without pyplot, so importing this
module changes no matplotlib backend (a notebook keeps showing its figures inline); each
function writes its PNG and returns the figure (a notebook displays it).
"""

from __future__ import annotations

import numpy as np
from matplotlib.figure import Figure

from cpgjax import io, stats
from cpgjax.algorithms import registry


def label(name: str) -> str:
    """A strategy's legend (its registry label)."""
    s = registry.STRATEGIES.get(name)
    return s.label if s else name


def colour(name: str) -> str:
    """A strategy's colour: its place in the registry."""
    names = list(registry.STRATEGIES)
    return f"C{names.index(name) % 10}" if name in names else "C9"


def figure(rows: int = 1, cols: int = 1, **kw):
    """``(figure, axes)`` without pyplot (``Figure.subplots``)."""
    fig = Figure(figsize=kw.pop("figsize", (7, 4.2)))
    return fig, fig.subplots(rows, cols, **kw)


def rolling_mean(x: np.ndarray, window: int) -> np.ndarray:
    """Trailing rolling mean along the last axis (shorter windows at the start), NaN-aware."""
    x = np.asarray(x, float)
    window = int(min(window, max(x.shape[-1], 1)))  # a longer window is the whole run
    valid = np.isfinite(x)
    c = np.cumsum(np.where(valid, x, 0.0), axis=-1)
    n = np.cumsum(valid, axis=-1)
    c = np.concatenate([np.zeros_like(c[..., :1]), c], axis=-1)
    n = np.concatenate([np.zeros_like(n[..., :1]), n], axis=-1)
    idx = np.arange(x.shape[-1]) + 1
    lo = np.maximum(idx - window, 0)
    s = c[..., idx] - c[..., lo]
    k = n[..., idx] - n[..., lo]
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(k > 0, s / k, np.nan)


def mean_and_band(curves: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Mean over seeds (axis 0) and its 95% confidence interval (none for one seed)."""
    m = np.nanmean(curves, axis=0)
    if curves.shape[0] < 2:
        return m, m, m
    half = stats.ci95(curves, axis=0)
    return m, m - half, m + half


def reward_curve(path, curves: dict[str, np.ndarray], title: str, window: int = 20) -> Figure:
    """Plot ``{strategy: best[S, G]}`` as rolling-mean curves with 95% bands; write the PNG
    to ``path`` (unless None) and return the figure."""
    fig, ax = figure()
    for alg, best in curves.items():
        rm = rolling_mean(best, window)
        m, lo, hi = mean_and_band(rm)
        g = np.arange(1, m.shape[0] + 1)
        n = best.shape[0]
        band = ", 95% CI" if n > 1 else ""
        ax.plot(
            g, m, color=colour(alg), label=f"{label(alg)} ({n} seed{'s' if n > 1 else ''}{band})"
        )
        if n > 1:
            ax.fill_between(g, lo, hi, color=colour(alg), alpha=0.25, linewidth=0)
    ax.set_xlabel("generation / epoch")
    ax.set_ylabel(f"best reward (rolling mean, {window})")
    ax.set_title(title)
    ax.grid(alpha=0.3)
    # below the axes, so it never covers a curve
    ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.16), ncol=2, frameon=False)
    if path is not None:
        io.write_figure(path, fig)
    return fig


def cpg_signals(path, signals: dict[str, np.ndarray], title: str = "CPG signals") -> Figure:
    """Plot ``{name: signal[T, 2]}`` one panel each (paper Fig. 2 / Fig. 3); write the PNG
    to ``path`` (unless None) and return the figure."""
    fig, axes = figure(len(signals), 1, figsize=(7, 2.2 * len(signals)), sharex=True, squeeze=False)
    for ax, (name, s) in zip(axes[:, 0], signals.items(), strict=True):
        ax.plot(s[:, 0], label="$a_1$")
        ax.plot(s[:, 1], label="$a_2$")
        ax.set_title(name, fontsize=10)
        ax.set_ylim(-1, 1)
        ax.grid(alpha=0.3)
    axes[0, 0].legend(loc="upper right")
    axes[-1, 0].set_xlabel("time step")
    fig.suptitle(title)
    if path is not None:
        io.write_figure(path, fig)
    return fig
