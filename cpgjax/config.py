"""A run as one typed value: what determines its numbers, and how it is run.

The tree (every node a frozen :class:`~cpgjax.fields.Checked` dataclass, validated once
when built):

- :class:`RunConfig`: a run folder's configuration, written as ``config.json``: its
  members (one :class:`TrainConfig` per strategy and experiment trained together), the
  seeds, why the backend was chosen, and its :class:`Execution`;
- :class:`TrainConfig`: everything that determines one member's numbers: the experiment
  it belongs to (a label), the strategy and that strategy's own settings dataclass
  (:mod:`cpgjax.algorithms.registry`), the body, the CPG sets and noise, the
  :class:`Protocol` reading, the network, generations, episode length, the concrete
  backend (resolved once per run) and its engine options;
- :class:`Protocol`: where the paper's text and its authors' code differ, one switch each;
- :class:`Execution`: how a run is carried out (chunk, checkpoints, final evaluation,
  curves, devices), which never changes its numbers.

The checkpoint fingerprint is a digest of the part that determines the numbers
(:func:`fingerprint`); ``config.json`` is :func:`to_json`.  Both carry the format
version :data:`FORMAT`; run folders of the first format (flat ``config.json``, no
version) are read by :mod:`cpgjax.migrate`, so every earlier run resumes.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import re
from typing import Any

from cpgjax import cpg, evaluate, fields, morphologies, physics, rbfn
from cpgjax.algorithms import registry
from cpgjax.fields import Checked, ConfigError, setting

FORMAT = 2
"""The version of ``config.json`` and of the checkpoint fingerprint."""

SEED_LIMIT = 2**64
"""Seeds are integers in ``[0, 2**64)``; each maps to its own key."""

MAX_GENERATIONS = 1_000_000
MAX_STEPS = 1_000_000
NOISE_STARTS = ("window", "episode")
CPG_ASSIGNMENTS = ("evaluation", "individual")
DELAY_LINES = ("history", "carried")


@dataclasses.dataclass(frozen=True)
class Protocol(Checked):
    """How an experiment is read where the paper's text and the authors' code differ.

    Every default is the paper's text (or, where the paper is silent, cpgjax's choice);
    :data:`PROTOCOLS` ``["authors-code"]`` sets every switch to the authors' code.  Each
    switch's help says which reading is which.
    """

    noise: str = setting(
        "signal",
        "signal: noise on the CPG signal only (the paper); state: in the oscillator, fed "
        "back (the authors' code)",
        choices=cpg.NOISE_PLACEMENTS,
    )
    noise_start: str = setting(
        "window",
        "window: noise from the start of the delayed kernels' window, max_delay steps "
        "before the episode (cpgjax); episode: from the episode's first output (the authors)",
        choices=NOISE_STARTS,
    )
    cpg_assignment: str = setting(
        "evaluation",
        "alternating tests: a CPG set per evaluation (the paper), or per EA individual, "
        "kept by survivors (the authors)",
        choices=CPG_ASSIGNMENTS,
    )
    start_phase: str = setting(
        "random",
        "a new individual's first episode: random phase (cpgjax), or fixed at the a1 "
        "maximum (the authors)",
        choices=evaluate.START_PHASES,
    )
    selection: str = setting(
        "shifted",
        "EA roulette: shifted, p ~ f - min f (cpgjax; defined for any fitness), or "
        "proportional, p = f / sum f (the authors; inverts when all f < 0)",
        choices=("shifted", "proportional"),
    )
    selection_values: str = setting(
        "previous",
        "EA selection reads each parent's previous evaluation, one physics call a "
        "generation (cpgjax), or a fresh re-evaluation before the children are made, two "
        "calls (the authors)",
        choices=("previous", "fresh"),
    )
    initial_clamp: bool = setting(
        True,
        "the initial population's learned centres are clamped to the signal's range "
        "(cpgjax), or only the children's (the authors)",
    )
    delay_line: str = setting(
        "history",
        "delayed kernels at an episode's start read the oscillator's own pre-history "
        "(cpgjax), or a carried delay line: zeros for a new individual, a survivor's last "
        "values (the authors)",
        choices=DELAY_LINES,
    )
    mutation_draw: str = setting(
        "distinct",
        "EA mutation: int(fraction * D) distinct parameters (cpgjax), or int(fraction * D) "
        "draws with replacement (the authors)",
        choices=("distinct", "replacement"),
    )

    def describe(self) -> str:
        """The switches that differ from the paper's reading, or ``paper``."""
        base = Protocol()
        diff = [
            f"{f.name} {getattr(self, f.name)}"
            for f in dataclasses.fields(self)
            if getattr(self, f.name) != getattr(base, f.name)
        ]
        return ", ".join(diff) if diff else "the paper's reading"

    def name(self) -> str:
        """A short name: the named reading (:data:`PROTOCOLS`) it is, else the nearest one
        and what differs (``authors-code but noise signal``)."""

        def diff(other: Protocol) -> list[str]:
            return [
                f"{f.name} {getattr(self, f.name)}"
                for f in dataclasses.fields(self)
                if getattr(self, f.name) != getattr(other, f.name)
            ]

        near, d = min(((n, diff(p)) for n, p in PROTOCOLS.items()), key=lambda x: len(x[1]))
        return near if not d else f"{near} but {', '.join(d)}"


EVALUATION_SWITCHES = ("noise", "noise_start", "start_phase", "delay_line", "initial_clamp")
"""The protocol switches every strategy trains on: the evaluation's and the initial
parameters' clamp (:func:`cpgjax.evaluate.init_theta`); the others are the algorithm's own
(:attr:`cpgjax.algorithms.registry.Strategy.switches`)."""

PROTOCOLS: dict[str, Protocol] = {
    "paper": Protocol(),
    "authors-code": Protocol(
        noise="state",
        noise_start="episode",
        cpg_assignment="individual",
        start_phase="fixed",
        selection="proportional",
        selection_values="fresh",
        initial_clamp=False,
        delay_line="carried",
        mutation_draw="replacement",
    ),
}
"""The named readings: the paper's text, and everything as the authors' code does it."""


@dataclasses.dataclass(frozen=True)
class TrainConfig(Checked):
    """Everything that determines one member's numbers (its seeds aside).

    Build one from an experiment: ``experiments.get("nominal").config("ea", steps=100)``.
    """

    experiment: str = setting(
        "custom", "the test this member belongs to (a label; the experiments set theirs)"
    )
    strategy: str = setting("ea", "the optimiser (cpgjax.algorithms.registry)")
    settings: Any = None  # the strategy's own settings dataclass (None: its defaults)
    body: str = setting(
        "half_cheetah",
        f"the body to train: {', '.join(morphologies.MORPHOLOGIES)}, or the path of a body "
        "file (.toml) or an MJCF model (.xml, every default; docs/bodies.md)",
        aliases=("--morphology",),
    )
    body_digest: str = setting(
        "",
        "SHA-256 of the body file and its MJCF (a body given as a path; set when built)",
        added=True,
    )
    cpg_sets: tuple[str, ...] = setting(
        ("nominal",),
        "CPG parameter sets an evaluation draws from",
        choices=None,
    )
    noise_sigma: float = setting(0.0, "std of the CPG noise", low=0.0, high=10.0)
    learn_centres: bool = setting(
        True, "the strategy learns the RBF centres; applies to every member"
    )
    protocol: Protocol = setting(Protocol(), "the protocol reading")
    network: rbfn.Network = setting(rbfn.Network(), "the network's settings")
    generations: int = setting(
        500,
        "generations (EA) or epochs (PI^BB); the paper's: 500",
        low=1,
        high=MAX_GENERATIONS,
    )
    steps: int = setting(
        1000,
        "episode length in env steps; the paper's: 1000",
        low=1,
        high=MAX_STEPS,
    )
    backend: str = setting("mujoco", "the concrete physics backend", choices=tuple(physics.ENGINES))
    engine: physics.EngineOptions = setting(physics.EngineOptions(), "the engines' settings")

    def check(self):
        # the strategy's name and settings class; its optional package is needed only to
        # train it (trainer.build_algorithm), not to read a saved run of it
        entry = registry.STRATEGIES.get(self.strategy)
        if entry is None:
            raise ConfigError("strategy", self.strategy, ", ".join(registry.STRATEGIES), "unknown")
        if self.settings is None:
            object.__setattr__(self, "settings", entry.settings())
        if not isinstance(self.settings, entry.settings):
            raise ConfigError(
                "settings",
                type(self.settings).__name__,
                entry.settings.__name__,
                "of the wrong type",
            )
        cpg.set_table(self.cpg_sets)  # validates the names
        self._check_body()
        physics.refuse_gpu_gaps(self.morph, self.backend)  # Ant on the GPU engines

    def _check_body(self) -> None:
        """A built-in name, or a body file whose content is the digest recorded (set here
        when none is): a run resumed on a changed model is refused in one line."""
        from cpgjax import bodyfile

        if self.body in morphologies.MORPHOLOGIES or not bodyfile.is_path(self.body):
            if self.body not in morphologies.MORPHOLOGIES:
                allowed = ", ".join(morphologies.MORPHOLOGIES)
                raise ConfigError(
                    "body", self.body, f"{allowed}, or the path of a body file (.toml) or an "
                    "MJCF model (.xml)", "unknown"
                )  # fmt: skip
            if self.body_digest:
                raise ConfigError("body_digest", self.body_digest, "'' for a built-in body")
            return
        now = bodyfile.digest(self.body)
        if not self.body_digest:
            object.__setattr__(self, "body_digest", now)
        elif self.body_digest != now:
            raise ConfigError(
                "body", self.body, "the files this run was made with (restore them), or a new "
                "run (--force, or another --out)",
                f"changed since this run was made (SHA-256 {now[:12]} now, {self.body_digest[:12]} "
                "when it was made)",
            )  # fmt: skip

    @property
    def label(self) -> str:
        return f"{self.experiment}/{self.strategy}"

    @property
    def morph(self) -> physics.Morphology:
        return morphologies.get(self.body)

    @property
    def eval_config(self) -> evaluate.EvalConfig:
        """The evaluation this member trains on."""
        morph = self.morph
        net = rbfn.RBFNConfig(
            **fields.to_dict(self.network),
            n_outputs=morph.sizes[2],
            learn_centres=self.learn_centres,
            delayed_outputs=morph.delayed_outputs,
        )
        p = self.protocol
        return evaluate.EvalConfig(
            steps=self.steps,
            cpg_sets=self.cpg_sets,
            noise_sigma=self.noise_sigma,
            network=net,
            backend=self.backend,
            morph=morph,
            noise_placement=p.noise,
            start_phase=p.start_phase,
            engine=self.engine,
            **_protocol_eval(p),
        )


def _protocol_eval(p: Protocol) -> dict:
    """The protocol's switches that the evaluation reads (where it has them)."""
    names = {f.name for f in dataclasses.fields(evaluate.EvalConfig)}
    return {k: getattr(p, k) for k in ("noise_start", "delay_line") if k in names}


@dataclasses.dataclass(frozen=True)
class Execution(Checked):
    """How a run is carried out; nothing here changes its numbers."""

    chunk: int = setting(
        10, "generations per compiled call between progress updates", low=1, high=MAX_GENERATIONS
    )
    checkpoint_every: int = setting(
        5, "write a checkpoint every N chunks", low=1, high=MAX_GENERATIONS
    )
    eval_episodes: int = setting(
        5,
        "episodes per policy, CPG set and noise level in the final evaluation",
        low=1,
        high=100_000,
    )
    window: int = setting(20, "rolling-mean window of the curves", low=1, high=MAX_GENERATIONS)
    devices: int | None = setting(
        None,
        "local devices to shard the seeds over",
        low=1,
        high=65_536,
    )
    tensorboard: bool = setting(
        False, "also write TensorBoard scalars into OUT/tensorboard (the tensorboard extra)"
    )


@dataclasses.dataclass(frozen=True)
class RunConfig(Checked):
    """A run folder's configuration: its members trained together, seeds and execution."""

    name: str = setting("alternating_noisy", "the run's name (an experiment, all, or a study's)")
    members: tuple[TrainConfig, ...] = ()
    seed: int = setting(0, "first seed; seeds are S..S+N-1", low=0, high=SEED_LIMIT - 1)
    seeds: int = setting(
        2,
        "number of seeds trained together",
        low=1,
        high=1_000_000,
    )
    backend_reason: str = ""
    execution: Execution = setting(Execution(), "how the run is carried out")
    format: int = FORMAT
    legacy_fingerprint: Any = None  # a migrated run's first-format fingerprint (its checkpoints)
    continued_from: Any = None  # {engine, generation, fingerprint}: its first generations' engine

    def check(self):
        if not self.members:
            raise ConfigError("members", [], "at least one member")
        if self.seed + self.seeds > SEED_LIMIT:
            raise ConfigError("seed", self.seed, f"seed + seeds <= 2**64 (seeds is {self.seeds})")
        backends = {m.backend for m in self.members}
        if len(backends) > 1:
            raise ConfigError("backend", sorted(backends), "one backend for every member")
        c = self.continued_from
        if c is not None and not _continuation_ok(c, self.backend):
            allowed = "absent, or {engine: another engine, generation: >= 1, fingerprint: SHA-256}"
            raise ConfigError("continued_from", c, allowed)

    @property
    def seed_list(self) -> list[int]:
        return list(range(self.seed, self.seed + self.seeds))

    @property
    def backend(self) -> str:
        return self.members[0].backend

    @property
    def engines(self) -> str:
        """The engines that trained it: ``mujoco``, or ``mujoco (1-310 on warp)`` for a run
        continued from another engine's (``python -m cpgjax.study --continue-from``)."""
        c = self.continued_from
        if c is None:
            return self.backend
        return f"{self.backend} (1-{c['generation']} on {c['engine']})"

    @property
    def experiments(self) -> list[str]:
        """The experiments of the members, in order, each once."""
        return list(dict.fromkeys(m.experiment for m in self.members))

    @property
    def strategies(self) -> list[str]:
        return list(dict.fromkeys(m.strategy for m in self.members))


def _continuation_ok(c, backend: str) -> bool:
    """Whether ``c`` is a ``RunConfig.continued_from``: another engine, its generation and
    the digest of its run's fingerprint."""
    return (isinstance(c, dict) and set(c) == {"engine", "generation", "fingerprint"}
            and c["engine"] in physics.ENGINES and c["engine"] != backend
            and type(c["generation"]) is int and c["generation"] >= 1
            and isinstance(c["fingerprint"], str)
            and re.fullmatch(r"[0-9a-f]{64}", c["fingerprint"]) is not None)  # fmt: skip


def default_seeds(backend: str) -> int:
    """Seeds when none are asked for: 2 on the C engine (a 2-core machine's 10 minutes), 10
    on a GPU engine."""
    return 2 if backend == "mujoco" else 10


# -- serialization -------------------------------------------------------------------------


def to_json(run: RunConfig) -> dict:
    """``config.json``: the tree serialized, with its format version."""
    d = fields.to_dict(run)
    for k in ("legacy_fingerprint", "continued_from"):
        if d[k] is None:
            d.pop(k)
    return d


def _decode_settings(value, data, path):
    # reading a saved run needs the strategy's settings class only, not its optional
    # package (a report of an evosax run on a machine without evosax)
    name = data.get("strategy")
    if not isinstance(name, str) or name not in registry.STRATEGIES:
        where = path.rsplit(".", 1)[0] + ".strategy"
        raise ConfigError(where, name, ", ".join(registry.STRATEGIES), "unknown")
    return fields.from_dict(registry.STRATEGIES[name].settings, value, prefix=path + ".")


def member_from_dict(d: Any, prefix: str = "") -> TrainConfig:
    """A member from :func:`member_dict`'s data (strict: ConfigError naming the key)."""
    return fields.from_dict(TrainConfig, d, prefix, decode={"settings": _decode_settings})


def from_json(d: Any, where: str = "config.json") -> RunConfig:
    """A :class:`RunConfig` from ``config.json``'s data, of any format (strict)."""
    if not isinstance(d, dict):
        raise ConfigError(where, type(d).__name__, "a JSON object", "of the wrong type")
    if "format" not in d:
        raise ConfigError(
            f"{where}: format", None, "a run folder's config (see migrate_v1)", "missing"
        )
    if d["format"] != FORMAT:
        raise ConfigError(f"{where}: format", d["format"], str(FORMAT), "unknown")

    def members(value, data, path):
        if not isinstance(value, list):
            raise ConfigError(path, value, "a list", "of the wrong type")
        return tuple(member_from_dict(m, f"{path}[{i}].") for i, m in enumerate(value))

    return fields.from_dict(RunConfig, d, f"{where}: ", decode={"members": members})


def numbers(m: TrainConfig) -> dict:
    """The part of a member that determines its numbers (generations aside: they may grow).

    Engine options count only for the member's own backend, settings marked
    ``numbers=False`` (warp's launch mode) not at all, and settings marked ``added`` only
    where they differ from their default (the fingerprints made before them stay valid).
    """

    def keep(obj):
        out = {}
        for f in dataclasses.fields(obj):
            meta = fields.meta(f)
            if not meta.get("numbers", True):
                continue
            v = getattr(obj, f.name)
            if meta.get("added") and v == f.default:
                continue
            out[f.name] = (
                keep(v)
                if dataclasses.is_dataclass(v)
                else fields.to_dict(v)
                if isinstance(v, tuple)
                else v
            )
        return out

    d = keep(m)
    d.pop("generations")
    engine = d.pop("engine")
    if m.backend in engine and engine[m.backend]:
        d["engine"] = {m.backend: engine[m.backend]}
    return d


def fingerprint_of(members, seeds) -> dict:
    """What a checkpoint must match to be resumed: the numbers of every member and the
    seeds, with their digest."""
    body = {"members": [numbers(m) for m in members], "seeds": [int(s) for s in seeds]}
    text = json.dumps(body, sort_keys=True, separators=(",", ":"))
    return {"format": FORMAT, "digest": hashlib.sha256(text.encode()).hexdigest(), **body}


def fingerprint(run: RunConfig) -> dict:
    """:func:`fingerprint_of` a run's members and seeds."""
    return fingerprint_of(run.members, run.seed_list)


def difference(a: Any, b: Any, path: str = "") -> str | None:
    """The first path where two JSON values differ, with both values (None if equal)."""
    if isinstance(a, dict) and isinstance(b, dict):
        for k in list(a) + [k for k in b if k not in a]:
            if k == "digest":
                continue
            d = difference(a.get(k), b.get(k), f"{path}.{k}" if path else k)
            if d:
                return d
        return None
    if isinstance(a, list) and isinstance(b, list) and len(a) == len(b):
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            d = difference(x, y, f"{path}[{i}]")
            if d:
                return d
        return None
    return None if a == b else f"{path}: {json.dumps(a)} there, {json.dumps(b)} here"
