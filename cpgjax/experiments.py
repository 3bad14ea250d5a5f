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
paper's future-work bodies (:mod:`cpgjax.morphologies`).  Walker2d draws its motor weights
``N(0, 0.1^2)`` (:data:`BODY_NETWORK`), in its own experiments and under any other one put
on it: from the paper's ``N(-1, 1)`` every walker falls within about 10 steps and ends
its episode, and training gains nothing (the bodies study keeps those runs as
``walker2d_*_paper_init``).

Each :class:`Experiment` is a factory: ``get("nominal").config("ea", steps=100)`` is the
:class:`~cpgjax.config.TrainConfig` of that test for that strategy.  Where the paper's
text and its authors' code differ, a :class:`~cpgjax.config.Protocol` says which reading
a run follows; the default is the paper's text, ``PROTOCOLS["authors-code"]`` the
authors' code.

A :class:`Study` (``study("noise")``) is a named list of :class:`StudyRun` values, the
runs that decide the paper's claims; :mod:`cpgjax.study` trains them.
"""

from __future__ import annotations

import dataclasses
from typing import Any

from cpgjax import cpg, physics
from cpgjax.algorithms import registry
from cpgjax.config import PROTOCOLS, Protocol, TrainConfig
from cpgjax.rbfn import Network

BODY_NETWORK: dict[str, Network] = {"walker2d": Network(weight_std=0.1)}
"""A built-in body's network settings where the paper's do not suit it."""


def body_network(body: str) -> Network:
    """The network settings an experiment on ``body`` starts from (the paper's, but
    :data:`BODY_NETWORK`)."""
    return BODY_NETWORK.get(body, Network())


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
    network: Network = Network()  # the network's settings where not the paper's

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
            network=network
            or (body_network(body) if body and body != self.morphology else self.network),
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
                network=body_network(body),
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


def own_cpg_sets(member: TrainConfig) -> tuple[str, ...] | None:
    """``member``'s CPG sets where they are not its experiment's (a study run's own), else None."""
    known = EXPERIMENTS.get(member.experiment)
    if known is None or tuple(member.cpg_sets) == tuple(known.cpg_sets):
        return None
    return tuple(member.cpg_sets)


def config(name: str, strategy: str = "ea", **overrides) -> TrainConfig:
    """``get(name).config(strategy, **overrides)``: the shorthand."""
    return get(name).config(strategy, **overrides)


# -- studies: the runs that decide each claim (trained by cpgjax.study) -------------

SEEDS = 10
"""Seeds of a study's runs (the claims need at least 10; rows under 10 are provisional)."""

THROUGHPUT = {"mujoco": 60_000, "warp": 500_000, "mjx": 25_000}
"""Env steps per second assumed by ``--list`` when nothing was measured in the study's
folder (measured: the C engine on a 2-core machine; MuJoCo Warp on one H200 at 1,200
worlds; MJX on one H100; benchmarks/README.md)."""


@dataclasses.dataclass(frozen=True)
class StudyRun:
    """One run of a study: what it trains and under which reading."""

    name: str
    experiment: str
    strategies: tuple[str, ...] = ("ea", "pibb")
    protocol: Protocol = Protocol()
    settings: tuple[tuple[str, Any], ...] = ()  # (strategy, its settings) where not default
    generations: int | None = None  # None: the experiment's
    question: str = ""  # what it decides
    cpg_sets: tuple[str, ...] | None = None  # None: the experiment's
    seeds: int | None = None  # None: the study's (a scaled-down call's --seeds overrides it)
    network: Network | None = None  # None: the experiment's

    def members(self, backend: str, *, generations=None, steps=None, engine=None) -> tuple:
        exp = get(self.experiment)
        own = dict(self.settings)
        return tuple(
            exp.config(
                s,
                settings=own.get(s),
                protocol=self.protocol,
                generations=generations or self.generations,
                steps=steps,
                cpg_sets=self.cpg_sets,
                network=self.network,
                backend=backend,
                engine=engine,
            )
            for s in self.strategies
        )

    def body(self) -> str:
        return get(self.experiment).morphology


@dataclasses.dataclass(frozen=True)
class Study:
    name: str
    description: str
    runs: tuple[StudyRun, ...]


def _authors_but(field: dataclasses.Field) -> StudyRun:
    paper = getattr(Protocol(), field.name)
    return StudyRun(
        f"authors_but_{field.name}",
        "alternating_noisy",
        protocol=dataclasses.replace(PROTOCOLS["authors-code"], **{field.name: paper}),
        question=f"the authors' code with the paper's {field.name} ({paper})",
    )


def studies() -> dict[str, Study]:
    from cpgjax.algorithms import ea

    noise = (
        StudyRun("paper", "alternating_noisy", question="Fig. 7 under the paper's reading"),
        StudyRun(
            "state_noise", "alternating_noisy", protocol=Protocol(noise="state"),
            question="the noise in the oscillator state, fed back (the authors' code)",
        ),
        StudyRun(
            "authors_code", "alternating_noisy", protocol=PROTOCOLS["authors-code"],
            question="every switch as the authors' code",
        ),
        *(_authors_but(f) for f in dataclasses.fields(Protocol)),
        StudyRun(
            "authors_pibb_nominal_set", "alternating_noisy", strategies=("pibb",),
            protocol=PROTOCOLS["authors-code"], cpg_sets=("nominal",),
            question="PI^BB under noise on the nominal CPG set only, every switch as the "
            "authors' code (their run_train.py's default, alt_cpgs False)",
        ),
        StudyRun(
            "authors_pibb_30_seeds", "alternating_noisy", strategies=("pibb",),
            protocol=PROTOCOLS["authors-code"], seeds=30,
            question="how often one PI^BB run under the authors' reading ends as low as "
            "theirs (51): 30 seeds",
        ),
    )  # fmt: skip
    paper = tuple(
        StudyRun(e, e, question=f"Fig. {fig}")
        for e, fig in (
            ("nominal_fixed", "5a"), ("nominal", "5b"), ("alternating", "6"),
            ("alternating_noisy", "7"),
        )
    )  # fmt: skip
    readings = (
        StudyRun(
            "alternating_individual", "alternating",
            protocol=Protocol(cpg_assignment="individual"),
            question="Fig. 6 with a CPG set per individual (the authors' code)",
        ),
        StudyRun(
            "nominal_1000", "nominal", generations=1000,
            question="Fig. 5b: the authors' EA runs went on to about 1000 generations",
        ),
        StudyRun(
            "fixed_authors_mutation", "nominal_fixed", strategies=("ea",),
            settings=(("ea", ea.EAConfig(mutation_fraction=0.2, mutation_sigma=0.02)),),
            question="Fig. 5a with the authors' committed fixed-centre mutation (20 %, 0.02)",
        ),
    )  # fmt: skip
    every = tuple(n for n, s in registry.STRATEGIES.items() if s.available())
    strategies = tuple(
        StudyRun(e, e, strategies=every, question=f"every strategy on {e}")
        for e in ("nominal", "alternating_noisy")
    )
    bodies = tuple(
        StudyRun(e, e, question=f"{e.split('_')[0]}: the paper's future work")
        for e in ("ant_nominal", "ant_alternating_noisy", "walker2d_nominal",
                  "walker2d_alternating_noisy")
    ) + tuple(
        StudyRun(f"{e}_paper_init", e, network=Network(), generations=156,
                 question="walker2d from the paper's init, weights N(-1, 1): every "
                 "controller falls within about 10 steps, and training gains nothing")
        for e in ("walker2d_nominal", "walker2d_alternating_noisy")
    )  # fmt: skip
    return {
        s.name: s
        for s in (
            Study("paper", "the paper's four experiments, EA and PI^BB", paper),
            Study(
                "noise",
                "EA and PI^BB under noise: the paper's reading, the authors' "
                "code's, and each of its switches alone",
                noise,
            ),
            Study("readings", "the other protocol readings", readings),
            Study("strategies", "every registered strategy as a baseline", strategies),
            Study("bodies", "Ant and Walker2d", bodies),
        )
    }


def study(name: str) -> Study:
    """The named study, or a ValueError listing them (``python -m cpgjax.study``)."""
    found = studies()
    if name not in found:
        raise ValueError(f"unknown study {name!r}; allowed: {', '.join(found)}")
    return found[name]
