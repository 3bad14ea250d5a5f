"""Intervals over seeds: one definition for the CLI, the report and the figures.

The interval of the mean (:func:`ci95`, :func:`difference`) says where the average run
lies; the prediction interval (:func:`prediction`, :func:`prediction_difference`) says
where one more run would land, which is what a claim about a single run (a paper's
curve) is tested against.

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


def difference(a, b) -> dict:
    """``{"mean", "ci95", "n"}`` of ``mean(a) - mean(b)`` over the finite values of two
    independent samples (Welch's t-interval); NaN half-width with fewer than two of either."""
    a, b = (np.asarray(x, float) for x in (a, b))
    a, b = a[np.isfinite(a)], b[np.isfinite(b)]
    n = (len(a), len(b))
    if min(n) < 2:
        mean = float(a.mean() - b.mean()) if min(n) else float("nan")
        return {"mean": mean, "ci95": float("nan"), "n": list(n)}
    half = _welch(a.var(ddof=1) / n[0], b.var(ddof=1) / n[1], n)
    return {"mean": float(a.mean() - b.mean()), "ci95": half, "n": list(n)}


def _welch(va: float, vb: float, n: tuple[int, int]) -> float:
    """Half-width ``t(0.975, df) * sqrt(va + vb)`` of two variance terms from samples of
    sizes ``n``, with Welch-Satterthwaite degrees of freedom; 0 when both are 0."""
    if va + vb == 0:
        return 0.0
    df = (va + vb) ** 2 / (va**2 / (n[0] - 1) + vb**2 / (n[1] - 1))
    return float(stats.t.ppf(0.975, df) * np.sqrt(va + vb))


def prediction(x) -> float:
    """Half-width of the 95% prediction interval for one more run around the mean of the
    finite values of ``x``: ``t(0.975, n-1) * sd * sqrt(1 + 1/n)``; NaN with fewer than two."""
    x = np.asarray(x, float)
    ok = x[np.isfinite(x)]
    n = len(ok)
    if n < 2:
        return float("nan")
    return float(stats.t.ppf(0.975, n - 1) * ok.std(ddof=1) * np.sqrt(1 + 1 / n))


def prediction_difference(a, b) -> float:
    """Half-width of the 95% prediction interval of one run of ``a`` minus one run of ``b``
    around ``mean(a) - mean(b)`` (independent samples; Welch-Satterthwaite degrees of
    freedom on the variances of a single new run); NaN with fewer than two of either."""
    a, b = (np.asarray(x, float) for x in (a, b))
    a, b = a[np.isfinite(a)], b[np.isfinite(b)]
    if min(len(a), len(b)) < 2:
        return float("nan")
    n = (len(a), len(b))
    return _welch(a.var(ddof=1) * (1 + 1 / n[0]), b.var(ddof=1) * (1 + 1 / n[1]), n)
