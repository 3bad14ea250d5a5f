"""The strategy registry: every optimiser that the trainer, CLI, replay and plots can name.

A :class:`Strategy` says how to build an :class:`~cpgjax.algorithms.Algorithm` from a
training configuration and the evaluation's functions (:class:`Build`), whether it learns
the RBF centres where the experiment lets it, and how many episodes its ``init`` costs.
Nothing outside this module names a strategy: adding one is its own module and one
entry in :data:`STRATEGIES`.

The paper's two are ``ea`` (Algorithm 1) and ``pibb`` (PI^BB); evosax's evolution
strategies (:mod:`cpgjax.algorithms.evosax_es`, the ``strategies`` extra) are baselines.
"""

from __future__ import annotations

import dataclasses
import importlib.util
from collections.abc import Callable
from typing import Any

from cpgjax.algorithms import Algorithm, ea, evosax_es, pibb


@dataclasses.dataclass(frozen=True)
class Build:
    """What a strategy is built from."""

    config: Any  # the cpgjax.trainer.TrainConfig (its strategy settings: .ea, .pibb, .es)
    init_theta: Callable  # key -> [D] random parameters (the network's init)
    project: Callable  # theta [N, D] -> theta clamped into range
    n_sets: int  # > 0: each individual keeps a CPG set of its own (the protocol)
    dim: int  # length of the flat parameter vector


@dataclasses.dataclass(frozen=True)
class Strategy:
    """One registered optimiser."""

    name: str
    label: str  # legend of the figures
    learns_centres: bool  # learns the RBF centres where the experiment lets it
    make: Callable[[Build], Algorithm]
    init_evaluations: Callable[[Any], int] = lambda config: 0  # episodes ``init`` costs
    requires: str | None = None  # a module it needs, from an extra

    def available(self) -> bool:
        """Whether its optional requirement imports."""
        return self.requires is None or importlib.util.find_spec(self.requires) is not None


def _ea(b: Build) -> Algorithm:
    return ea.make(b.config.ea, b.init_theta, project=b.project, n_sets=b.n_sets)


def _pibb(b: Build) -> Algorithm:
    return pibb.make(b.config.pibb, b.init_theta)


def _evosax(name: str) -> Callable[[Build], Algorithm]:
    def make(b: Build) -> Algorithm:
        return evosax_es.make(name, b.config.es, b.init_theta, b.dim)

    return make


_EVOSAX = {
    "open_es": "OpenAI-ES (evosax)",
    "snes": "SNES (evosax)",
    "pgpe": "PGPE (evosax)",
    "sep_cma_es": "Sep-CMA-ES (evosax)",
    "cma_es": "CMA-ES (evosax)",
}

STRATEGIES: dict[str, Strategy] = {
    s.name: s
    for s in (
        Strategy("ea", "Evolutionary (Algorithm 1)", True, _ea, lambda c: c.ea.pop_size),
        Strategy("pibb", "RL-PI$^{BB}$", False, _pibb),
        *(
            Strategy(name, label, False, _evosax(name), requires="evosax")
            for name, label in _EVOSAX.items()
        ),
    )
}
"""Every strategy by name."""

PAPER = ("ea", "pibb")
"""The paper's two methods (what ``--algorithm both`` trains)."""


def get(name: str) -> Strategy:
    """The named strategy, or a ValueError listing the names (and a missing extra)."""
    if name not in STRATEGIES:
        raise ValueError(f"unknown algorithm {name!r}; allowed: {', '.join(STRATEGIES)}")
    s = STRATEGIES[name]
    if not s.available():
        raise ValueError(
            f"algorithm {name!r} needs the {s.requires} package: pip install 'cpgjax[strategies]'"
        )
    return s
