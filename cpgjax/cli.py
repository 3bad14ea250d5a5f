"""The command line of ``python -m cpgjax.run``, generated from the configuration tree.

Every setting of :mod:`cpgjax.config`'s tree is a flag, made from its field here (name,
type, choices, help and default all come from the field; nothing is written twice):

- a member's settings: ``--generations``, ``--steps``, ``--body`` (alias ``--morphology``:
  a built-in body, or a body file or MJCF path, docs/bodies.md), ``--cpg-sets``,
  ``--noise-sigma``, ``--learn-centres``, ``--backend`` (plus ``auto``);
- the protocol's switches (``--noise``, ``--noise-start``, ...; ``--protocol NAME`` sets
  them all to a named reading first);
- the network's (``--network-*``) and the engines' (``--mjx-*``, ``--warp-graph``);
- every registered strategy's own settings (``--<strategy>-<field>``);
- the run's seeds and its :class:`~cpgjax.config.Execution` (``--chunk``, ...).

:func:`build` turns the parsed flags into a :class:`~cpgjax.config.RunConfig` (a new run,
or a saved one with the flags given on top), resolving the backend once; a value that
breaks a field's rule is a :class:`UsageError` naming the flag.
"""

from __future__ import annotations

import argparse
import dataclasses
import typing
from typing import Any

from cpgjax import config as config_lib
from cpgjax import fields, morphologies, physics, rbfn
from cpgjax.algorithms import registry
from cpgjax.fields import ConfigError
from cpgjax.io import UsageError  # noqa: F401  (raised by the flags' checks; io maps it to 2)


@dataclasses.dataclass(frozen=True)
class Option:
    """One generated flag: which field of which node of the tree it sets."""

    flag: str  # "--ea-pop-size"
    dest: str  # argparse's name for it
    node: str  # "run", "member", "protocol", "network", an engine, "execution", or a strategy
    field: dataclasses.Field
    hint: Any
    aliases: tuple[str, ...] = ()


MEMBER_FIELDS = (
    "generations",
    "steps",
    "body",
    "cpg_sets",
    "noise_sigma",
    "learn_centres",
    "backend",
)
ENGINES: dict[str, type] = {
    f.name: fields.hints(physics.EngineOptions)[f.name]
    for f in dataclasses.fields(physics.EngineOptions)
}
"""Each engine with options of its own (a field of :class:`cpgjax.physics.EngineOptions`,
named as its backend): its flags are ``--<engine>-<field>``."""
NODES: dict[str, type] = {
    "run": config_lib.RunConfig,
    "member": config_lib.TrainConfig,
    "protocol": config_lib.Protocol,
    "network": rbfn.Network,
    **ENGINES,
    "execution": config_lib.Execution,
}
PREFIX = {"network": "network", **{e: e for e in ENGINES}}
NOT_FLAGS = {
    "run": {"name", "members", "backend_reason", "format", "legacy_fingerprint", "continued_from"}
}


def options() -> list[Option]:
    """Every generated flag, from the tree and the strategy registry as they are now."""
    out = []
    nodes = dict(NODES)
    for name, s in registry.STRATEGIES.items():
        nodes[name] = s.settings
    for node, cls in nodes.items():
        hints = fields.hints(cls)
        for f in dataclasses.fields(cls):
            if node == "member" and f.name not in MEMBER_FIELDS:
                continue
            if f.name in NOT_FLAGS.get(node, ()) or dataclasses.is_dataclass(hints[f.name]):
                continue  # a node of the tree (run.execution): its fields are the flags
            m = fields.meta(f)
            prefix = (
                registry.STRATEGIES[node].prefix
                if node in registry.STRATEGIES
                else PREFIX.get(node)
            )
            base = m.get("flag") or f.name
            flag = "--" + (f"{prefix}-" if prefix else "") + base.replace("_", "-")
            dest = flag[2:].replace("-", "_")
            out.append(Option(flag, dest, node, f, hints[f.name], tuple(m.get("aliases", ()))))
    return out


def _default_text(o: Option) -> str:
    if o.node == "member" and o.field.name != "backend":
        return "the experiment's"
    if o.field.name == "seeds" and o.node == "run":
        return "2 on the mujoco backend, 10 on warp and mjx"
    if o.field.name == "devices":
        return "all on mjx, 1 otherwise"
    if o.node == "member":
        return "auto"
    d = o.field.default
    if d is None:
        return "the model's" if o.node in ENGINES else "none"
    if isinstance(d, tuple):
        return ",".join(map(str, d))
    return str(d).lower() if isinstance(d, bool) else str(d)


def _parser_type(hint):
    inner = typing.get_args(hint)[0] if type(None) in typing.get_args(hint) else hint
    if typing.get_origin(inner) is tuple:
        return lambda s: tuple(x.strip() for x in s.split(",") if x.strip())
    return {int: int, float: float, str: str}.get(inner, str)


def add_options(p: argparse.ArgumentParser, nodes=None, skip=()) -> None:
    """Add the generated flags to ``p``, grouped by node: every one, or those of ``nodes``
    but for the fields named in ``skip`` (``"execution.tensorboard"``)."""
    titles = {
        "member": ("training", "what determines the numbers, besides the protocol"),
        "protocol": (
            "protocol",
            "where the paper's text and its authors' code differ (README: Protocol); the "
            "defaults are the paper's reading",
        ),
        "network": ("network", None),
        **{e: ("engines", "the physics backends' own settings") for e in ENGINES},
        "execution": ("execution", "how the run is carried out (never changes its numbers)"),
    }
    groups: dict[str, Any] = {}
    for o in options():
        if (nodes is not None and o.node not in nodes) or f"{o.node}.{o.field.name}" in skip:
            continue
        title = titles.get(
            o.node,
            ("strategy settings", "each strategy's own settings")
            if o.node in registry.STRATEGIES
            else ("run", None),
        )
        if title[0] not in groups:
            groups[title[0]] = p.add_argument_group(title[0], title[1])
            if title[0] == "protocol":
                groups[title[0]].add_argument(
                    "--protocol",
                    choices=list(config_lib.PROTOCOLS),
                    default=None,
                    help="a named reading: paper (default) or authors-code (every switch below "
                    "as the authors' code); the switches given as flags override it",
                )
        _add(groups[title[0]], o, _default_text(o))


def _add(group, o: Option, default_text: str, refuse_in_argparse: bool = True) -> None:
    """The argparse flag of option ``o`` (its type, choices or metavar from the field;
    ``refuse_in_argparse=False``: the choices are only shown, the node's own check refuses
    a bad one, in one line)."""
    m = fields.meta(o.field)
    kw: dict[str, Any] = dict(
        dest=o.dest, default=None, help=f"{m.get('help', '')} (default: {default_text})"
    )
    inner = typing.get_args(o.hint)[0] if type(None) in typing.get_args(o.hint) else o.hint
    if inner is bool:
        kw["action"] = argparse.BooleanOptionalAction
    else:
        kw["type"] = _parser_type(o.hint)
        choices = m.get("choices")
        if o.node == "member" and o.field.name == "backend":
            choices = physics.BACKENDS
        if choices and typing.get_origin(inner) is not tuple and not refuse_in_argparse:
            kw["metavar"] = "{" + ",".join(map(str, choices)) + "}"
        elif choices and typing.get_origin(inner) is not tuple:
            kw["choices"] = list(choices)
        elif typing.get_origin(inner) is tuple:
            kw["metavar"] = "A,B"
        else:
            kw["metavar"] = "N" if inner is int else "X"
    group.add_argument(o.flag, *o.aliases, **kw)


def node_options(cls) -> list[Option]:
    """The flags of a program's own settings node ``cls`` (a :class:`cpgjax.fields.Checked`
    dataclass): ``--<field>`` each."""
    hints = fields.hints(cls)
    out = []
    for f in dataclasses.fields(cls):
        flag = "--" + (fields.meta(f).get("flag") or f.name).replace("_", "-")
        out.append(Option(flag, flag[2:].replace("-", "_"), cls.__name__, f, hints[f.name]))
    return out


def add_node(p: argparse.ArgumentParser, cls, none: str = "none") -> None:
    """Add the flags of ``cls`` (:func:`node_options`) to ``p``, each with its default
    (``none``: how a default of None reads)."""
    for o in node_options(cls):
        d = o.field.default
        text = none if d is None else str(d).lower() if isinstance(d, bool) else str(d)
        _add(p, o, text, refuse_in_argparse=False)  # read_node's one-line error


def read_node(args: argparse.Namespace, cls):
    """``cls`` from the flags :func:`add_node` added (a UsageError naming a bad one)."""
    opts = node_options(cls)
    given = {o.field.name: getattr(args, o.dest) for o in opts if getattr(args, o.dest) is not None}
    try:
        return cls(**given)
    except ConfigError as e:
        raise _rename(e, {o.field.name: o.flag for o in opts}) from None


def given(args: argparse.Namespace) -> dict[Option, Any]:
    """The generated flags the user gave, with their values."""
    return {o: getattr(args, o.dest) for o in options() if getattr(args, o.dest, None) is not None}


def algorithms(value: str) -> list[str]:
    """``--algorithm``: comma-separated registered names, or ``both`` (the paper's two)."""
    out: list[str] = []
    for n in [x.strip() for x in value.split(",") if x.strip()] or [value]:
        for name in registry.PAPER if n == "both" else [n]:
            try:
                registry.get(name)
            except ValueError as e:
                raise UsageError(f"--algorithm: {e}") from None
            if name not in out:
                out.append(name)
    return out


def _rename(e: ConfigError, flags: dict[str, str]) -> UsageError:
    """The error under the flag the user typed (or the field's own name)."""
    name = e.name.split(".")[-1].split(": ")[-1]
    return UsageError(str(e.renamed(flags.get(name, e.name))))


def argv(values: dict[Option, Any]) -> list[str]:
    """The command-line words that give ``values`` (what :func:`given` read) again."""
    out = []
    for o, v in values.items():
        if isinstance(v, bool):
            out.append(o.flag if v else "--no-" + o.flag[2:])
        else:
            out += [o.flag, ",".join(map(str, v)) if isinstance(v, tuple) else str(v)]
    return out


def engine_options(values: dict[Option, Any], base=None):
    """``base`` (default: every engine's defaults) with the given engine flags applied."""
    base = base if base is not None else physics.EngineOptions()
    return dataclasses.replace(base, **{e: _replace(getattr(base, e), e, values) for e in ENGINES})


def execution(values: dict[Option, Any], base: config_lib.Execution) -> config_lib.Execution:
    """``base`` with the given execution flags applied (a UsageError naming a bad one)."""
    return _replace(base, "execution", values)


def _replace(obj, node: str, values: dict[Option, Any]):
    """``obj`` with the given flags of ``node`` applied (a UsageError naming a bad flag)."""
    mine = {o.field.name: v for o, v in values.items() if o.node == node}
    if not mine:
        return obj
    try:
        return dataclasses.replace(obj, **mine)
    except ConfigError as e:
        raise _rename(e, {o.field.name: o.flag for o in values if o.node == node}) from None


def _member(m: config_lib.TrainConfig, values: dict[Option, Any], preset) -> config_lib.TrainConfig:
    protocol = preset if preset is not None else m.protocol
    engine = engine_options(values, m.engine)
    member_values = {
        o: v for o, v in values.items() if o.node == "member" and o.field.name != "backend"
    }
    body = next((v for o, v in member_values.items() if o.field.name == "body"), None)
    if body is not None:  # another body: its own digest and network settings
        from cpgjax import experiments

        net = experiments.body_network(body)
        m = dataclasses.replace(m, body="half_cheetah", body_digest="", network=net)
    m = dataclasses.replace(
        m,
        protocol=_replace(protocol, "protocol", values),
        network=_replace(m.network, "network", values),
        engine=engine,
        settings=_replace(m.settings, m.strategy, values),
    )
    return _replace(m, "member", member_values)


def build(
    experiment: str,
    algorithm: str | None,
    values: dict[Option, Any],
    protocol_name: str | None,
    saved: config_lib.RunConfig | None = None,
) -> config_lib.RunConfig:
    """The run the flags ask for: a new one, or ``saved`` with the given flags on top."""
    from cpgjax import experiments

    preset = config_lib.PROTOCOLS[protocol_name] if protocol_name else None
    backend_flag = next(
        (v for o, v in values.items() if o.node == "member" and o.field.name == "backend"), None
    )
    if saved is None:
        try:
            backend, reason = physics.resolve(backend_flag or "auto")
        except ValueError as e:
            raise UsageError(f"--backend: {e}") from None
        if backend_flag and backend_flag != "auto":
            reason = "asked for (--backend)"
        names = list(experiments.PAPER) if experiment == "all" else [experiment]
        if backend_flag in (None, "auto"):  # a body the GPU engine cannot simulate: the C engine
            body_flag = next((v for o, v in values.items() if o.field.name == "body"), None)
            for n in names:
                body = morphologies.get(body_flag or experiments.get(n).morphology)
                backend, reason = physics.fallback(body, backend, reason)
        base = [
            experiments.get(n).config(a, backend=backend)
            for n in names
            for a in algorithms(algorithm or "both")
        ]
        run = config_lib.RunConfig(
            name=experiment,
            members=tuple(base),
            backend_reason=reason,
            seeds=config_lib.default_seeds(backend),
        )
    else:
        run = saved
        if backend_flag and backend_flag not in ("auto", saved.backend):
            raise UsageError(
                f"--backend {backend_flag}: this run was made on the {saved.backend} backend, "
                "and a run never resumes on another backend; allowed: --backend "
                f"{saved.backend}"
            )
        if algorithm and algorithms(algorithm) != saved.strategies:
            raise UsageError(
                f"--algorithm {algorithm}: this run trains {','.join(saved.strategies)}; a "
                "resumed run keeps its strategies"
            )
    trained = {m.strategy for m in run.members}
    for o in values:
        if o.node in registry.STRATEGIES and o.node not in trained:
            raise UsageError(
                f"{o.flag} sets a setting of {o.node}, which this run does not train "
                f"(it trains {', '.join(sorted(trained))})"
            )
    _check_engine_flags(values, run.backend)
    run = dataclasses.replace(run, execution=_replace(run.execution, "execution", values))
    devices = run.execution.devices
    if devices not in (None, 1) and physics.ENGINES[run.backend].host_callback:
        raise UsageError(
            f"--devices={devices} shards seeds over devices, which the {run.backend} backend "
            "does not use: it simulates each generation in one host call (on every core, or "
            "on one GPU); allowed: --devices 1"
        )
    members = tuple(_member(m, values, preset) for m in run.members)
    run = dataclasses.replace(run, members=members)
    if saved is None:
        _show_bodies(members)
    run = _replace(run, "run", values)
    return dataclasses.replace(run, execution=_replace(run.execution, "execution", values))


def _show_bodies(members) -> None:
    """Print what a body given as a path is, and the gait proposed for it (the user sees
    what cpgjax chose before it trains)."""
    from cpgjax import bodyfile

    for body in dict.fromkeys(m.body for m in members):
        if body not in morphologies.MORPHOLOGIES:
            for line in bodyfile.describe(body):
                print(f"cpgjax: {line}", flush=True)


def _check_engine_flags(values: dict[Option, Any], backend: str) -> None:
    for o in values:
        if o.node in ENGINES and o.node != backend:
            raise UsageError(
                f"{o.flag} applies to the {o.node} backend only; the backend is {backend}"
            )


def flag_of(node: str, name: str) -> str:
    """The flag of a field (for messages)."""
    for o in options():
        if o.node == node and o.field.name == name:
            return o.flag
    return name
