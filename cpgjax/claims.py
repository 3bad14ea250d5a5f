"""The paper's claims, and the rules that decide each from per-seed results.

A :class:`Claim` names the figure, the experiment and what the paper says, as a test on
one strategy's per-seed measure (``above``, ``below`` or ``near`` a value) or on the
difference of two (``less``, ``greater``, ``equal``).  The measure is the final best reward
(its rolling mean, as the paper plots it) or, for "locomotion", the forward velocity of the
final best controller in the run's final evaluation.

The paper's curves are single runs, so each claim is read twice by :func:`judge`: as a
claim about the average run (the 95% interval of the mean over seeds; Student t, Welch's
for a difference) and as a claim about one run (the 95% prediction interval for one more
run, and how many seeds, or pairs of seeds for a difference, land on the claimed side).
Each reading gets a verdict: reproduced, not reproduced or undecided, provisional under
:data:`PROVISIONAL` seeds.  :mod:`cpgjax.report` writes the table; nothing here reads files.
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
    measure: str = "reward"  # or "velocity" (m/s, the final evaluation's): see MEASURES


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
    Claim(
        "7",
        "alternating_noisy",
        "PI^BB: no meaningful locomotion",
        "below",
        "pibb",
        value=0.1,
        measure="velocity",
    ),
    Claim(
        "7",
        "alternating_noisy",
        "PI^BB ends as low as the authors' run (51)",
        "below",
        "pibb",
        value=51,
    ),  # how often one run fails as theirs did
    Claim("7", "alternating_noisy", "EA beats PI^BB under noise", "greater", "ea", "pibb"),
)

MEASURES = {
    "reward": "final best reward (rolling mean)",
    "velocity": "forward velocity of the final best controller, m/s",
}
"""What a claim's numbers are."""

AUTHORS = {
    ("nominal_fixed", "ea"): (558.0, "558 (20 % / σ 0.02 mutation)"),
    ("nominal", "ea"): (944.0, "944"),
    ("alternating", "ea"): (1026.0, "1026"),
    ("alternating_noisy", "ea"): (1140.0, "1140"),
    ("alternating_noisy", "pibb"): (51.0, "51 (−39 at epoch 150)"),
}
"""The authors' single run of each claim's strategy, as the paper plots it: the rolling
mean (window 21, the authors' notebook) of the best reward in the CSV logs of their public
repository (``results/ea``, ``results/rl``) at generation 500.  Their raw bests at 500 are
567, 962, 1007 and 1129 for the EA; PI^BB's log is already a rolling mean.  Rewards only:
the logs hold no velocity."""

RULES = (
    "Verdicts, from the 95% interval of the mean over seeds (Student t; Welch's for a "
    "difference), the *mean* column: *above/below X*: reproduced when the whole interval is "
    "on the claimed side of X, not reproduced when it is wholly on the other; *near X*: "
    "reproduced when the interval lies within the stated margin of X (±20 % of 1200, ±25 % "
    "of 400), not reproduced when it lies wholly outside it; *A below / beats B*: the "
    "interval of A − B on the claimed side of 0 (or wholly on the other); *A matches B*: the "
    "interval of A − B within ±20 % of B's mean (or wholly outside it); anything else is "
    "undecided.  The paper's curves are single runs, so each claim is also read as a claim "
    "about one run, the *one run* columns: the same rules on the 95% prediction interval "
    "for one more run (t(0.975, n−1)·sd·√(1 + 1/n); for a difference, one run of A minus "
    "one run of B), and the share of seeds (for a difference: of all pairs of an A seed and "
    "a B seed) on the claimed side; the authors' single run is marked inside or outside "
    "that interval.  'No meaningful locomotion' is read on the forward velocity of the "
    "final best controller in the run's final evaluation (its training CPG sets at its "
    "training noise, mean over episodes), below 0.1 m/s (5 m in the 50 s episode); the "
    "reward is no measure of it, as it subtracts the control cost.  Rows with fewer than "
    f"{PROVISIONAL} seeds are provisional."
)


def holds(claim: Claim, x: np.ndarray, b_mean: float = float("nan")) -> np.ndarray:
    """Where values ``x`` (a strategy's, or differences A − B) are on the claim's side."""
    x = np.asarray(x, float)
    if claim.kind == "above":
        return x > claim.value
    if claim.kind == "below":
        return x < claim.value
    if claim.kind == "near":
        return np.abs(x - claim.value) <= claim.margin * claim.value
    if claim.kind == "greater":
        return x > 0
    if claim.kind == "less":
        return x < 0
    return np.abs(x) <= claim.margin * abs(b_mean)  # equal


def decide(claim: Claim, lo: float, hi: float, b_mean: float = float("nan")) -> str:
    """The verdict of ``claim`` on an interval ``[lo, hi]`` of its measure (or of A − B)."""
    if claim.kind == "equal":
        m = claim.margin * abs(b_mean)
        return within(lo, hi, -m, m)
    if claim.kind == "near":
        return within(lo, hi, claim.value * (1 - claim.margin), claim.value * (1 + claim.margin))
    if claim.kind in ("greater", "less"):
        return beyond(lo, hi, 0.0, above=claim.kind == "greater")
    return beyond(lo, hi, claim.value, above=claim.kind == "above")


def judge(claim: Claim, finals: dict[str, np.ndarray], authors: float | None = None) -> dict | None:
    """Both verdicts of ``claim`` on per-seed values of its measure ``{strategy: [S]}`` (None
    when a strategy it needs is missing): ``{"n", "a", "b", "diff", "verdict", "one_run"}``,
    ``one_run`` being ``{"mean", "half", "as_claimed", "of", "verdict", "authors_inside"}``
    (``authors``: the authors' single run, for ``authors_inside``; None: not known)."""
    if claim.a not in finals or (claim.b and claim.b not in finals):
        return None
    a = np.asarray(finals[claim.a], float)
    row = {"n": stats.summary(a)["n"], "a": stats.summary(a), "b": None, "diff": None}
    b_mean = float("nan")
    if claim.b:
        b = np.asarray(finals[claim.b], float)
        row["b"] = stats.summary(b)
        b_mean = row["b"]["mean"]
        d = row["diff"] = stats.difference(a, b)
        row["n"] = min(d["n"])
        centre, half = d["mean"], stats.prediction_difference(a, b)
        fa, fb = a[np.isfinite(a)], b[np.isfinite(b)]
        sample = (fa[:, None] - fb[None, :]).ravel()  # every pair of an A seed and a B seed
    else:
        d = row["a"]
        centre, half = d["mean"], stats.prediction(a)
        sample = a[np.isfinite(a)]
    suffix = " (provisional)" if row["n"] < PROVISIONAL else ""
    row["verdict"] = decide(claim, d["mean"] - d["ci95"], d["mean"] + d["ci95"], b_mean) + suffix
    lo, hi = centre - half, centre + half
    inside = None
    if authors is not None and not claim.b and np.isfinite(half):
        inside = bool(lo <= authors <= hi)
    row["one_run"] = {
        "mean": centre,
        "half": half,
        "as_claimed": int(holds(claim, sample, b_mean).sum()),
        "of": int(sample.size),
        "verdict": decide(claim, lo, hi, b_mean) + suffix,
        "authors_inside": inside,
    }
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
