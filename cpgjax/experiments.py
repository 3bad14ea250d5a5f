"""The paper's four experiments (Sec. IV.C; Tables I and II) as named, typed configs.

============== ================================= ===== =====================
name           CPG input                          noise EA centres
============== ================================= ===== =====================
nominal_fixed  nominal set                        0     fixed (like PI^BB)
nominal        nominal set                        0     learned
alternating    one of nominal/medium/high per     0     learned
               evaluation, drawn at random
alternating_   as alternating                     0.05  learned
noisy
============== ================================= ===== =====================

PI^BB always uses fixed centres.  500 generations (epochs) of 1000-step episodes.
All four train Half Cheetah; ``ant_nominal``, ``ant_alternating_noisy``,
``walker2d_nominal`` and ``walker2d_alternating_noisy`` are the same tests on the
paper's future-work bodies (:mod:`cpgjax.morphologies`).

Where the paper's text and its authors' code differ, a :class:`Protocol` says which
reading a run follows; the default is the paper's text, ``PROTOCOLS["authors-code"]``
the authors' code.
"""

from __future__ import annotations

import dataclasses

from cpgjax import cpg, morphologies, physics
from cpgjax.algorithms import registry
from cpgjax.evaluate import START_PHASES, EvalConfig
from cpgjax.rbfn import RBFNConfig

ALGORITHMS = registry.PAPER  # what "both" trains
CPG_ASSIGNMENTS = ("evaluation", "individual")


@dataclasses.dataclass(frozen=True)
class Protocol:
    """How an experiment is read where the paper's text and the authors' code differ.

    - ``noise``: ``signal``, noise on the CPG input signal only (the paper's Fig. 3 text),
      or ``state``, added to the oscillator's activations and fed back (the authors' code);
    - ``cpg_assignment`` (alternating tests): ``evaluation``, a set drawn for every
      evaluation ("each agent in the generation and each rollout in the epoch randomly
      gets one of the three CPG signals"), or ``individual``, drawn when an EA individual
      is created and kept at every re-evaluation (a PI^BB rollout is its own individual);
    - ``start_phase`` of a new individual's first episode: ``random`` (a random warm-up)
      or ``fixed`` (the a1 maximum, as the authors' code; PI^BB rollouts are all new).
    """

    noise: str = "signal"
    cpg_assignment: str = "evaluation"
    start_phase: str = "random"

    def __post_init__(self):
        for name, value, allowed in [
            ("noise", self.noise, cpg.NOISE_PLACEMENTS),
            ("cpg_assignment", self.cpg_assignment, CPG_ASSIGNMENTS),
            ("start_phase", self.start_phase, START_PHASES),
        ]:
            if value not in allowed:
                raise ValueError(f"{name}={value!r} is unknown; allowed: {', '.join(allowed)}")


PROTOCOLS = {
    "paper": Protocol(),
    "authors-code": Protocol(noise="state", cpg_assignment="individual", start_phase="fixed"),
}


@dataclasses.dataclass(frozen=True)
class Experiment:
    """One of the paper's tests."""

    name: str
    description: str
    cpg_sets: tuple[str, ...]
    noise_sigma: float
    ea_learn_centres: bool
    generations: int = 500
    steps: int = 1000
    morphology: str = "half_cheetah"  # cpgjax.morphologies

    def eval_config(
        self,
        algorithm: str,
        *,
        steps: int | None = None,
        backend: str = "auto",
        network: RBFNConfig | None = None,
        protocol: Protocol = Protocol(),
        engine: physics.EngineOptions = physics.EngineOptions(),
        morphology: str | None = None,
    ) -> EvalConfig:
        """The evaluation an algorithm trains on in this experiment (``morphology``: its own)."""
        learn = self.ea_learn_centres and check_algorithm(algorithm).learns_centres
        morph = morphologies.get(morphology or self.morphology)
        net = dataclasses.replace(
            network or RBFNConfig(),
            learn_centres=learn,
            n_outputs=morph.sizes[2],
            delayed_outputs=morph.delayed_outputs,
        )
        return EvalConfig(
            steps=self.steps if steps is None else steps,
            cpg_sets=self.cpg_sets,
            noise_sigma=self.noise_sigma,
            network=net,
            backend=backend,
            morph=morph,
            noise_placement=protocol.noise,
            start_phase=protocol.start_phase,
            engine=engine,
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
            "random CPG set per evaluation (Fig. 6)",
            cpg.SET_NAMES,
            0.0,
            ea_learn_centres=True,
        ),
        Experiment(
            "alternating_noisy",
            "random CPG set per evaluation, signal noise 0.05 (Fig. 7)",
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
                    "random CPG set per evaluation, signal noise 0.05",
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


def check_algorithm(name: str) -> registry.Strategy:
    """The registered strategy ``name``, or a ValueError listing them."""
    return registry.get(name)
