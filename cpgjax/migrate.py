"""Run folders of the first format (before the configuration tree), read as format 2.

A first-format ``config.json`` is the flat dict of the old command line's options (no
``format`` key); its checkpoints carry a fingerprint of the old ``TrainConfig``.
:func:`migrate_v1` builds the :class:`~cpgjax.config.RunConfig` it describes, with the
motor layer as the dot product those runs computed (``Network(motor="dot")``, their
numbers), and :func:`v1_fingerprint` the fingerprint its checkpoints were written with,
so such a run resumes bit for bit (``tests/test_config.py`` resumes one made by the old
version, ``tests/data/v1``).
"""

from __future__ import annotations

import dataclasses
from typing import Any

from cpgjax import physics, rbfn
from cpgjax.algorithms import registry
from cpgjax.config import PROTOCOLS, Execution, Protocol, RunConfig
from cpgjax.fields import ConfigError

V1_KEYS = (
    "algorithm", "generations", "steps", "backend", "seed", "seeds", "chunk",
    "checkpoint_every", "eval_episodes", "window", "mjx_iterations", "mjx_ls_iterations",
    "warp_graph", "morphology", "protocol", "noise", "cpg_assignment", "start_phase",
    "ea_pop_size", "ea_n_children", "ea_mutation_fraction", "ea_mutation_sigma",
    "pibb_n_rollouts", "pibb_sigma0", "pibb_decay", "pibb_h", "es_population", "es_sigma0",
    "es_learning_rate", "experiment", "out",
)  # fmt: skip


def is_v1(d: Any) -> bool:
    """Whether ``config.json``'s data is of the first format (flat, no version)."""
    return isinstance(d, dict) and "format" not in d and "experiment" in d and "algorithm" in d


def _v1_members(d: dict) -> list[tuple[str, str]]:
    from cpgjax import experiments

    names = list(experiments.PAPER) if d["experiment"] == "all" else [d["experiment"]]
    algs: list[str] = []
    for a in str(d["algorithm"]).split(","):
        for n in registry.PAPER if a.strip() == "both" else [a.strip()]:
            if n and n not in algs:
                algs.append(n)
    return [(e, a) for e in names for a in algs]


V1_LAST = ("noise", "ea_pop_size", "pibb_sigma0", "es_population")
"""Keys that every config.json of the first format's last version has."""


def v1_fingerprint(d: dict, backend: str) -> dict | None:
    """The fingerprint the first format wrote into its checkpoints, from its config.json
    (None for its earliest versions, whose checkpoints are not resumed)."""
    from cpgjax import experiments

    if any(k not in d for k in V1_LAST):
        return None
    es = {k: d[f"es_{k}"] for k in ("population", "sigma0", "learning_rate")}
    out = []
    for name, alg in _v1_members(d):
        exp = experiments.get(name)
        m = {
            "experiment": name,
            "algorithm": alg,
            "steps": d["steps"] if d.get("steps") is not None else exp.steps,
            "backend": backend,
            "ea": {
                k: d[f"ea_{k}"]
                for k in ("pop_size", "n_children", "mutation_fraction", "mutation_sigma")
            },
            "pibb": {k: d[f"pibb_{k}"] for k in ("n_rollouts", "sigma0", "decay", "h")},
            "es": es,
            "protocol": {k: d[k] for k in ("noise", "cpg_assignment", "start_phase")},
        }
        body = d.get("morphology") or exp.morphology
        if body != "half_cheetah":
            m["morphology"] = body
        if backend == "mjx":
            m["mjx"] = {
                "unroll": 1,
                "iterations": d.get("mjx_iterations"),
                "ls_iterations": d.get("mjx_ls_iterations"),
                "while_linesearch": True,
            }
        m["seeds"] = list(range(d["seed"], d["seed"] + d["seeds"]))
        out.append(m)
    return {"members": out}


def migrate_v1(d: dict, backend: str, reason: str = "") -> RunConfig:
    """The :class:`RunConfig` of a first-format ``config.json`` (``backend``: the concrete
    backend its checkpoints were made on); ConfigError naming a bad key."""
    from cpgjax import experiments

    unknown = [k for k in d if k not in V1_KEYS]
    if unknown:
        raise ConfigError(
            f"config.json: {unknown[0]}", d[unknown[0]], "a first-format key", "unknown"
        )
    preset = PROTOCOLS.get(d.get("protocol") or "paper", Protocol())
    protocol = dataclasses.replace(
        preset, **{k: d[k] for k in ("noise", "cpg_assignment", "start_phase") if d.get(k)}
    )
    # (the earliest first-format files lack the protocol and strategy keys: the defaults)
    engine = physics.EngineOptions(
        physics.MJXOptions(
            iterations=d.get("mjx_iterations"), ls_iterations=d.get("mjx_ls_iterations")
        ),
        physics.WarpOptions(d.get("warp_graph") or "step"),
    )
    members = []
    for name, alg in _v1_members(d):
        entry = registry.get(alg)
        prefix = {"ea": "ea", "pibb": "pibb"}.get(alg, "es")  # the first format's flags
        own = {
            f.name: d[f"{prefix}_{f.name}"]
            for f in dataclasses.fields(entry.settings)
            if f"{prefix}_{f.name}" in d
        }
        members.append(
            experiments.get(name).config(
                alg,
                settings=entry.settings(**own),
                body=d.get("morphology"),
                protocol=protocol,
                network=rbfn.Network(motor="dot"),  # its numbers: the motor layer as a dot
                generations=d.get("generations"),
                steps=d.get("steps"),
                backend=backend,
                engine=engine,
            )
        )
    ex = Execution(
        **{k: d[k] for k in ("chunk", "checkpoint_every", "eval_episodes", "window") if k in d}
    )
    return RunConfig(
        name=d["experiment"],
        members=tuple(members),
        seed=d["seed"],
        seeds=d["seeds"],
        backend_reason=reason,
        execution=ex,
        legacy_fingerprint=v1_fingerprint(d, backend),
    )
