"""Figures in the paper's form: reward curves (Figs. 5-7) and CPG signals (Figs. 2-3).

Reward curves show the rolling mean of the best fitness per generation; with several
seeds, the mean over seeds and a band: the 95% confidence interval (Student t over seeds)
from 5 seeds on, the min-max range over 2-4 seeds.
"""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from cpgjax import io, stats  # noqa: E402
from cpgjax.algorithms import registry  # noqa: E402

LABELS = {name: s.label for name, s in registry.STRATEGIES.items()}
COLOURS = {name: f"C{i}" for i, name in enumerate(registry.STRATEGIES)}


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
    """Mean over seeds (axis 0) and a band: the 95% CI from 5 seeds on, else min-max."""
    m = np.nanmean(curves, axis=0)
    n = curves.shape[0]
    if n < 2:
        return m, m, m
    if n < 5:  # a t-interval over 2-4 seeds is too wide to read; show the range
        return m, np.nanmin(curves, axis=0), np.nanmax(curves, axis=0)
    half = stats.ci95(curves, axis=0)
    return m, m - half, m + half


def band_name(n: int) -> str:
    """What :func:`mean_and_band`'s band is for ``n`` seeds."""
    return "" if n < 2 else ("min-max over seeds" if n < 5 else "95% CI")


def reward_curve(path, curves: dict[str, np.ndarray], title: str, window: int = 20):
    """Plot ``{algorithm: best[S, G]}`` as rolling-mean curves with 95% bands; write PNG."""
    fig, ax = plt.subplots(figsize=(7, 4.2))
    for alg, best in curves.items():
        rm = rolling_mean(best, window)
        m, lo, hi = mean_and_band(rm)
        g = np.arange(1, m.shape[0] + 1)
        n = best.shape[0]
        band = f", band: {band_name(n)}" if n > 1 else ""
        label = f"{LABELS.get(alg, alg)} ({n} seed{'s' if n > 1 else ''}{band})"
        ax.plot(g, m, color=COLOURS.get(alg), label=label)
        if n > 1:
            ax.fill_between(g, lo, hi, color=COLOURS.get(alg), alpha=0.25, linewidth=0)
    ax.set_xlabel("generation / epoch")
    ax.set_ylabel(f"best reward (rolling mean, {window})")
    ax.set_title(title)
    ax.grid(alpha=0.3)
    ax.legend(loc="lower right")
    io.write_figure(path, fig)
    plt.close(fig)
    return path


def cpg_signals(path, signals: dict[str, np.ndarray], title: str = "CPG signals"):
    """Plot ``{name: signal[T, 2]}`` one panel each (paper Fig. 2 / Fig. 3); write PNG."""
    fig, axes = plt.subplots(
        len(signals), 1, figsize=(7, 2.2 * len(signals)), sharex=True, squeeze=False
    )
    for ax, (name, s) in zip(axes[:, 0], signals.items(), strict=True):
        ax.plot(s[:, 0], label="$a_1$")
        ax.plot(s[:, 1], label="$a_2$")
        ax.set_title(name, fontsize=10)
        ax.set_ylim(-1, 1)
        ax.grid(alpha=0.3)
    axes[0, 0].legend(loc="upper right")
    axes[-1, 0].set_xlabel("time step")
    fig.suptitle(title)
    io.write_figure(path, fig)
    plt.close(fig)
    return path
