"""The strategy registry: every optimiser that the trainer, CLI, replay and plots can name.

A :class:`Strategy` is a name, its own settings dataclass (a frozen
:class:`~cpgjax.fields.Checked` one; its defaults are the strategy's defaults) and a
constructor ``make(settings, build) -> Algorithm`` from those settings and the
evaluation's functions (:class:`Build`).  Nothing outside this module and the strategy's
own module names a strategy or its settings: adding one, with settings of its own, is its
module and one :func:`register` call; the command line (one flag per setting,
``--<name>-<field>``), ``config.json``, the checkpoint fingerprint, the summary and the
report follow from the entry.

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
    """What a strategy is built from, besides its settings: the evaluation's functions."""

    init_theta: Callable  # key -> [D] random parameters (the network's init)
    project: Callable  # theta [N, D] -> theta clamped into range
    n_sets: int  # > 0: each individual keeps a CPG set of its own (the protocol)
    dim: int  # length of the flat parameter vector
    protocol: Any = None  # the run's cpgjax.config.Protocol (the EA's switches)
    signal_tail: Callable | None = None  # Ask -> [N, H, 2] (a carried delay line), or None
    flags: Any = None  # {switch: flag} read instead of the protocol's values (cpgjax.traced)


@dataclasses.dataclass(frozen=True)
class Strategy:
    """One registered optimiser."""

    name: str
    label: str  # legend of the figures
    settings: type  # its settings dataclass; ``settings()`` are its defaults
    make: Callable[[Any, Build], Algorithm]  # (settings, build) -> the algorithm
    learns_centres: bool = False  # learns the RBF centres where the experiment lets it
    init_evaluations: Callable[[Any, Any], int] = lambda settings, protocol: 0
    requires: str | None = None  # a module it needs, from an extra
    switches: tuple[str, ...] = ()
    """The protocol switches (:class:`cpgjax.config.Protocol`) its algorithm reads, besides
    the evaluation's (:data:`cpgjax.config.EVALUATION_SWITCHES`), which every strategy
    trains on; it is built with every other switch at its default, so members that differ
    only in switches it does not read train once (:func:`cpgjax.trainer.essence`)."""

    def available(self) -> bool:
        """Whether its optional requirement imports."""
        return self.requires is None or importlib.util.find_spec(self.requires) is not None

    @property
    def prefix(self) -> str:
        """Its settings' command-line prefix: ``--<prefix>-<field>``."""
        return self.name.replace("_", "-")


def _ea(settings: ea.EAConfig, b: Build) -> Algorithm:
    p = b.protocol
    switches = {}
    if p is not None:  # the protocol's EA switches (cpgjax.config.Protocol), or their flags
        flags = b.flags or {}
        switches = dict(
            selection=flags.get("selection", p.selection),
            selection_values=p.selection_values,
            mutation_draw=flags.get("mutation_draw", p.mutation_draw),
        )
    return ea.make(
        settings, b.init_theta, project=b.project, n_sets=b.n_sets, signal_tail=b.signal_tail,
        **switches,
    )  # fmt: skip


def _ea_init_evaluations(settings: ea.EAConfig, protocol) -> int:
    """The EA evaluates its initial population once, unless each generation re-evaluates it
    before selecting (the authors' "fresh" selection values)."""
    fresh = protocol is not None and protocol.selection_values == "fresh"
    return 0 if fresh else settings.pop_size


def _pibb(settings: pibb.PIBBConfig, b: Build) -> Algorithm:
    return pibb.make(settings, b.init_theta)


def _evosax(name: str) -> Callable[[Any, Build], Algorithm]:
    def make(settings, b: Build) -> Algorithm:
        return evosax_es.make(name, settings, b.init_theta, b.dim)

    return make


STRATEGIES: dict[str, Strategy] = {}
"""Every strategy by name, in registration order."""


def register(strategy: Strategy) -> Strategy:
    """Add ``strategy`` to the registry (ValueError if its name is taken); returns it."""
    if strategy.name in STRATEGIES:
        raise ValueError(f"a strategy named {strategy.name!r} is already registered")
    if not (dataclasses.is_dataclass(strategy.settings) and isinstance(strategy.settings, type)):
        raise ValueError(f"strategy {strategy.name!r}: settings must be a dataclass type")
    STRATEGIES[strategy.name] = strategy
    return strategy


def unregister(name: str) -> None:
    """Remove a registered strategy (tests register throwaway ones)."""
    STRATEGIES.pop(name, None)


register(
    Strategy("ea", "Evolutionary (Algorithm 1)", ea.EAConfig, _ea, True, _ea_init_evaluations,
             switches=("cpg_assignment", "selection", "selection_values", "mutation_draw"))
)  # fmt: skip
register(Strategy("pibb", "RL-PI$^{BB}$", pibb.PIBBConfig, _pibb))
for _name, _label, _settings in (
    ("open_es", "OpenAI-ES (evosax)", evosax_es.OpenESConfig),
    ("snes", "SNES (evosax)", evosax_es.ESConfig),
    ("pgpe", "PGPE (evosax)", evosax_es.PGPEConfig),
    ("sep_cma_es", "Sep-CMA-ES (evosax)", evosax_es.ESConfig),
    ("cma_es", "CMA-ES (evosax)", evosax_es.ESConfig),
):
    register(Strategy(_name, _label, _settings, _evosax(_name), requires="evosax"))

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
