"""The paper's four experiments (Sec. IV.C; Tables I and II) as named, typed configs.

============== ================================= ===== =====================
name           CPG input                          noise EA centres
============== ================================= ===== =====================
nominal_fixed  nominal set                        0     fixed (like PI^BB)
nominal        nominal set                        0     learned
alternating    nominal/medium/high drawn at       0     learned
               random (per evaluation or per
               individual: the protocol)
alternating_   as alternating                     0.05  learned
noisy
============== ================================= ===== =====================

PI^BB always uses fixed centres.  500 generations (epochs) of 1000-step episodes.
All four train Half Cheetah; ``ant_nominal``, ``ant_alternating_noisy``,
``walker2d_nominal`` and ``walker2d_alternating_noisy`` are the same tests on the
paper's future-work bodies (:mod:`cpgjax.morphologies`).

Each :class:`Experiment` is a factory: ``get("nominal").config("ea", steps=100)`` is the
:class:`~cpgjax.config.TrainConfig` of that test for that strategy.  Where the paper's
text and its authors' code differ, a :class:`~cpgjax.config.Protocol` says which reading
a run follows; the default is the paper's text, ``PROTOCOLS["authors-code"]`` the
authors' code.
"""

from __future__ import annotations

import dataclasses

from cpgjax import cpg, physics
from cpgjax.algorithms import registry
from cpgjax.config import Protocol, TrainConfig
from cpgjax.rbfn import Network


@dataclasses.dataclass(frozen=True)
class Experiment:
    """One of the paper's tests: a factory of :class:`~cpgjax.config.TrainConfig` values."""

    name: str
    description: str
    cpg_sets: tuple[str, ...]
    noise_sigma: float
    ea_learn_centres: bool  # learning strategies learn the centres (else fixed, like PI^BB)
    generations: int = 500
    steps: int = 1000
    morphology: str = "half_cheetah"  # cpgjax.morphologies

    def config(
        self,
        strategy: str = "ea",
        *,
        settings=None,
        body: str | None = None,
        protocol: Protocol | None = None,
        network: Network | None = None,
        generations: int | None = None,
        steps: int | None = None,
        backend: str = "auto",
        engine: physics.EngineOptions | None = None,
        cpg_sets: tuple[str, ...] | None = None,
        noise_sigma: float | None = None,
    ) -> TrainConfig:
        """This test for ``strategy``; every argument left None is the experiment's (or the
        default).  ``backend="auto"`` is resolved here (:func:`cpgjax.physics.resolve`)."""
        entry = registry.get(strategy)
        concrete = backend if backend in physics.ENGINES else physics.resolve(backend)[0]
        return TrainConfig(
            experiment=self.name,
            strategy=strategy,
            settings=settings,
            body=body or self.morphology,
            cpg_sets=self.cpg_sets if cpg_sets is None else tuple(cpg_sets),
            noise_sigma=self.noise_sigma if noise_sigma is None else noise_sigma,
            learn_centres=self.ea_learn_centres and entry.learns_centres,
            protocol=protocol or Protocol(),
            network=network or Network(),
            generations=self.generations if generations is None else generations,
            steps=self.steps if steps is None else steps,
            backend=concrete,
            engine=engine or physics.EngineOptions(),
        )


EXPERIMENTS: dict[str, Experiment] = {
    e.name: e
    for e in (
        Experiment(
            "nominal_fixed",
            "nominal CPG, fixed centres for both methods (Fig. 5a)",
            ("nominal",),
            0.0,
            ea_learn_centres=False,
        ),
        Experiment(
            "nominal",
            "nominal CPG, EA learns centres (Fig. 5b)",
            ("nominal",),
            0.0,
            ea_learn_centres=True,
        ),
        Experiment(
            "alternating",
            "the three CPG sets alternating (Fig. 6)",
            cpg.SET_NAMES,
            0.0,
            ea_learn_centres=True,
        ),
        Experiment(
            "alternating_noisy",
            "the three CPG sets alternating, noise 0.05 (Fig. 7)",
            cpg.SET_NAMES,
            0.05,
            ea_learn_centres=True,
        ),
        *(
            Experiment(
                f"{body}_{name}",
                f"{body}: {what} (the paper's future work)",
                sets,
                noise,
                ea_learn_centres=True,
                morphology=body,
            )
            for body in ("ant", "walker2d")
            for name, what, sets, noise in (
                ("nominal", "nominal CPG, EA learns centres", ("nominal",), 0.0),
                (
                    "alternating_noisy",
                    "the three CPG sets alternating, noise 0.05",
                    cpg.SET_NAMES,
                    0.05,
                ),
            )
        ),
    )
}

PAPER = ("nominal_fixed", "nominal", "alternating", "alternating_noisy")
"""The paper's four tests (what ``python -m cpgjax.run all`` trains); the others are Ant's
and Walker2d's."""


def get(name: str) -> Experiment:
    """The named experiment, or a ValueError listing the valid names."""
    if name not in EXPERIMENTS:
        raise ValueError(f"unknown experiment {name!r}; allowed: {', '.join(EXPERIMENTS)}")
    return EXPERIMENTS[name]


def config(name: str, strategy: str = "ea", **overrides) -> TrainConfig:
    """``get(name).config(strategy, **overrides)``: the shorthand."""
    return get(name).config(strategy, **overrides)
