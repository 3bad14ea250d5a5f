"""The paper's claims, and the rules that decide each from per-seed final rewards.

A :class:`Claim` names the figure, the experiment and what the paper says, as a test on
the final best reward of one strategy (``above``, ``below`` or ``near`` a value) or on
the difference of two (``less``, ``greater``, ``equal``).  :func:`judge` applies it to
one reading's per-seed values with 95% intervals over seeds (Student t; Welch's for a
difference, :mod:`cpgjax.stats`) and returns a verdict: reproduced, not reproduced or
undecided, provisional under :data:`PROVISIONAL` seeds.  :mod:`cpgjax.report` writes the
table; nothing here reads files.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from cpgjax import stats

PROVISIONAL = 10
"""Rows resting on fewer seeds are marked provisional."""


@dataclasses.dataclass(frozen=True)
class Claim:
    """A claim of the paper and its test."""

    figure: str
    experiment: str
    text: str
    kind: str  # above, below, near: strategy a against value; less, greater, equal: a - b
    a: str
    b: str | None = None
    value: float | None = None
    margin: float = 0.0  # near: a fraction of value; equal: a fraction of b's mean


CLAIMS = (
    Claim("5a", "nominal_fixed", "EA (fixed centres) below PI^BB", "less", "ea", "pibb"),
    Claim("5b", "nominal", "EA matches PI^BB", "equal", "ea", "pibb", margin=0.2),
    Claim("6", "alternating", "EA above 1000", "above", "ea", value=1000),
    Claim("6", "alternating", "PI^BB stuck near 400", "near", "pibb", value=400, margin=0.25),
    Claim(
        "7",
        "alternating_noisy",
        "EA ≈ 1200 within 500 generations",
        "near",
        "ea",
        value=1200,
        margin=0.2,
    ),  # fmt: skip
    Claim("7", "alternating_noisy", "PI^BB: no meaningful locomotion", "below", "pibb", value=100),
    Claim("7", "alternating_noisy", "EA beats PI^BB under noise", "greater", "ea", "pibb"),
)

AUTHORS = {
    ("nominal_fixed", "ea"): "567 (20 % / σ 0.02 mutation)",
    ("nominal", "ea"): "962",
    ("alternating", "ea"): "1007",
    ("alternating_noisy", "ea"): "1129",
    ("alternating_noisy", "pibb"): "51 (−39 at epoch 150)",
}
"""The authors' logged best reward at generation 500 of their single runs (the CSV logs of
their public repository, ``results/ea`` and ``results/rl``), where a claim's strategy has
one."""

RULES = (
    "Verdicts, from the 95% interval over seeds (Student t; Welch's for a difference): "
    "*above/below X*: reproduced when the whole interval is on the claimed side of X, not "
    "reproduced when it is wholly on the other; *near X*: reproduced when the interval lies "
    "within the stated margin of X (±20 % of 1200, ±25 % of 400), not reproduced when it "
    "lies wholly outside it; *A below / beats B*: the interval of A − B on the claimed side of "
    "0 (or wholly on the other); *A matches B*: the interval of A − B within ±20 % of B's mean "
    "(or wholly outside it); anything else is undecided.  'No meaningful locomotion' is read "
    "as a final best reward below 100 (about 0.1 m/s over the 50 s episode).  Rows with "
    f"fewer than {PROVISIONAL} seeds are provisional."
)


def judge(claim: Claim, finals: dict[str, np.ndarray]) -> dict | None:
    """The verdict of ``claim`` on per-seed final rewards ``{strategy: [S]}`` (None when a
    strategy it needs is missing): ``{"n", "a", "b", "diff", "verdict"}``."""
    if claim.a not in finals or (claim.b and claim.b not in finals):
        return None
    a = finals[claim.a]
    row = {"n": stats.summary(a)["n"], "a": stats.summary(a), "b": None, "diff": None}
    if claim.b:
        row["b"] = stats.summary(finals[claim.b])
        d = row["diff"] = stats.difference(a, finals[claim.b])
        row["n"] = min(d["n"])
        lo, hi = d["mean"] - d["ci95"], d["mean"] + d["ci95"]
        if claim.kind == "equal":
            m = claim.margin * abs(row["b"]["mean"])
            verdict = within(lo, hi, -m, m)
        else:
            verdict = beyond(lo, hi, 0.0, above=claim.kind == "greater")
    else:
        s = row["a"]
        lo, hi = s["mean"] - s["ci95"], s["mean"] + s["ci95"]
        if claim.kind == "near":
            verdict = within(
                lo, hi, claim.value * (1 - claim.margin), claim.value * (1 + claim.margin)
            )
        else:
            verdict = beyond(lo, hi, claim.value, above=claim.kind == "above")
    row["verdict"] = verdict + (" (provisional)" if row["n"] < PROVISIONAL else "")
    return row


def beyond(lo: float, hi: float, x: float, above: bool) -> str:
    """Whether the interval ``[lo, hi]`` lies above (or below) ``x``, the other way, or neither."""
    if not (np.isfinite(lo) and np.isfinite(hi)):
        return "undecided"
    if (lo > x) if above else (hi < x):
        return "reproduced"
    if (hi < x) if above else (lo > x):
        return "not reproduced"
    return "undecided"


def within(lo: float, hi: float, a: float, b: float) -> str:
    """Whether the interval ``[lo, hi]`` lies within ``[a, b]``, wholly outside it, or neither."""
    if not (np.isfinite(lo) and np.isfinite(hi)):
        return "undecided"
    if a <= lo and hi <= b:
        return "reproduced"
    if hi < a or lo > b:
        return "not reproduced"
    return "undecided"
