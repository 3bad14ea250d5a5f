"""Confidence intervals over seeds: one definition for the CLI, the report and the figures.

A seed whose value is NaN (a diverged run) is left out of both the mean and the interval,
and the count says how many seeds remain.
"""

from __future__ import annotations

import warnings

import numpy as np
from scipy import stats


def ci95(x, axis: int = 0) -> np.ndarray:
    """Half-width of the 95% t-interval of the mean of the finite values along ``axis``.

    NaN where fewer than two values are finite.
    """
    x = np.asarray(x, float)
    ok = np.isfinite(x)
    n = ok.sum(axis=axis)
    with np.errstate(invalid="ignore", divide="ignore"), warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # fewer than two values: NaN below
        sd = np.nanstd(np.where(ok, x, np.nan), axis=axis, ddof=1)
        half = stats.t.ppf(0.975, np.maximum(n - 1, 1)) * sd / np.sqrt(n)
    return np.where(n >= 2, half, np.nan)


def summary(x) -> dict:
    """``{"mean", "ci95", "n"}`` over the finite values of a 1-D sequence (JSON-ready)."""
    x = np.asarray(x, float)
    ok = x[np.isfinite(x)]
    return {
        "mean": float(ok.mean()) if len(ok) else float("nan"),
        "ci95": float(ci95(x)),
        "n": int(len(ok)),
    }
