"""Body files: a user's own MuJoCo model as a :class:`~cpgjax.physics.Morphology`.

A body file is a short TOML file beside an MJCF model (docs/bodies.md lists every key)::

    model = "quadruped.xml"          # the MJCF, relative to this file
    frame_skip = 5                   # physics steps per env step
    [reward]
    ctrl_cost = 0.1                  # - ctrl_cost |a|^2 per step
    [gait]
    delayed = ["hip_fr", "knee_fr"]  # actuators that read the half-period-delayed kernels

Every key has a default: the forward velocity of the root body along x, no termination,
and a gait proposed from the model (:func:`propose_gait`: left against right legs, diagonal
pairs for four).  A bare ``.xml`` path is a body file of defaults only.  The schema is a
tree of :class:`~cpgjax.fields.Checked` dataclasses read with
:func:`~cpgjax.fields.from_dict`, so an unknown key, a wrong type or a bad value is one
line naming the file, the key and what is allowed; the model's own checks (actuators with
a ``ctrlrange``, names that exist) are one line each too (:class:`cpgjax.io.UsageError`).

Everything here reads files and returns values; nothing prints (:func:`describe` gives the
lines the command line shows).  A body is recorded in a run by its path and the SHA-256 of
its body file and MJCF (:func:`digest`; files they include are not part of it).
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import os
import tomllib
from typing import NamedTuple

import mujoco
import numpy as np

from cpgjax import physics
from cpgjax.fields import Checked, ConfigError, from_dict, setting
from cpgjax.io import UsageError

SUFFIXES = (".toml", ".xml")
AXES = ("x", "y", "z")
MAX_NAMES = 12
"""Names listed in a one-line error at most (a Menagerie model has many bodies)."""


@dataclasses.dataclass(frozen=True)
class Forward(Checked):
    """What is rewarded as forward motion: a qpos entry, or a floating body along an axis."""

    body: str | None = setting(
        None,
        "a body whose position along `axis` is rewarded (as Ant's torso); it must float on "
        "the model's first joint, a free joint (default: the root body's qpos)",
    )
    qpos: int | None = setting(
        None, "the qpos entry whose displacement is rewarded (default: the root's x)", low=0
    )
    axis: str = setting("x", "the direction of travel (with body, or by default)", choices=AXES)


@dataclasses.dataclass(frozen=True)
class Reward(Checked):
    """The weights of the per-step reward terms."""

    forward: float = setting(1.0, "weight of the forward velocity")
    ctrl_cost: float = setting(0.1, "weight of the control cost |a|^2", low=0.0)
    healthy: float = setting(0.0, "reward per healthy step (see [healthy])", low=0.0)
    contact_cost: float = setting(0.0, "weight of |clip(cfrc_ext)|^2 (as Ant's)", low=0.0)
    contact_force_range: tuple[float, ...] = setting(
        (-1.0, 1.0), "[low, high] the external contact forces are clipped to"
    )

    def check(self):
        lo_hi = self.contact_force_range
        if len(lo_hi) != 2 or not lo_hi[0] < lo_hi[1]:
            raise ConfigError("contact_force_range", list(lo_hi), "[low, high] with low < high")


@dataclasses.dataclass(frozen=True)
class BoundSpec(Checked):
    """``low < qpos < high`` (``<=`` when inclusive) of a qpos entry or a 1-dof joint."""

    qpos: int | None = setting(None, "the qpos entry", low=0)
    joint: str | None = setting(None, "or a hinge or slide joint's name")
    low: float | None = setting(None, "lower bound (default: none)")
    high: float | None = setting(None, "upper bound (default: none)")
    inclusive: bool = setting(False, "the bounds themselves are healthy")

    def check(self):
        if (self.qpos is None) == (self.joint is None):
            raise ConfigError("qpos", self.qpos, "exactly one of qpos and joint", "ambiguous")
        if self.low is not None and self.high is not None and not self.low < self.high:
            raise ConfigError("low", self.low, f"< high ({self.high})")


@dataclasses.dataclass(frozen=True)
class Healthy(Checked):
    """When the body is healthy, and whether an unhealthy step ends the episode."""

    bounds: tuple[BoundSpec, ...] = setting((), "healthy while every bound holds")
    finite: bool = setting(False, "healthy only while qpos and qvel are finite")
    terminate: bool = setting(False, "the first unhealthy step ends the episode")


@dataclasses.dataclass(frozen=True)
class Gait(Checked):
    """Which actuators read the CPG's half-period-delayed kernels."""

    delayed: tuple[str, ...] | None = setting(
        None, "actuator names ('#3': the fourth actuator); default: proposed from the model"
    )


@dataclasses.dataclass(frozen=True)
class BodyFile(Checked):
    """A body file's contents, every key with its default."""

    model: str | None = setting(None, "the MJCF model, relative to the body file")
    name: str | None = setting(None, "the body's name (default: the body file's stem)")
    frame_skip: int = setting(5, "physics steps per env step", low=1, high=10_000)
    reset_noise: float = setting(0.1, "scale s of the reset noise", low=0.0, high=100.0)
    reset_qvel: str = setting(
        "normal", "qvel0 + s N(0, 1) (normal) or + U(-s, s) (uniform)", choices=physics.RESET_QVEL
    )
    gym_id: str = setting("", "Gymnasium's environment of the same body (replay compares)")
    forward: Forward = setting(Forward(), "the forward motion")
    reward: Reward = setting(Reward(), "the reward terms")
    healthy: Healthy = setting(Healthy(), "health and termination")
    gait: Gait = setting(Gait(), "the gait")


class Body(NamedTuple):
    """A loaded body: its morphology, the digest of its files, what was proposed for it."""

    morph: physics.Morphology
    digest: str
    notes: tuple[str, ...]  # e.g. the proposed gait, for the user to see


def is_path(body: str) -> bool:
    """Whether ``body`` names a file (a body file or an MJCF) rather than a built-in body."""
    return body.lower().endswith(SUFFIXES) or os.sep in body or "/" in body


def _exists(path: str) -> None:
    """UsageError unless ``path`` is an existing body file or MJCF."""
    from cpgjax import morphologies

    allowed = (f"the path of a body file (.toml) or an MJCF model (.xml), or a built-in body "
               f"({', '.join(morphologies.MORPHOLOGIES)})")  # fmt: skip
    if not path.lower().endswith(SUFFIXES):
        suffix = os.path.splitext(path)[1]
        raise UsageError(f"body file {path} has suffix {suffix!r}; allowed: {allowed}")
    if not os.path.isfile(path):
        where = f"from {os.getcwd()}"
        raise UsageError(f"body file {path} does not exist ({where}); allowed: {allowed}")


def _read_toml(path: str) -> dict:
    try:
        with open(path, "rb") as f:
            return tomllib.load(f)
    except tomllib.TOMLDecodeError as e:
        raise UsageError(
            f"{path}: not valid TOML ({e}); fix the file (docs/bodies.md lists its keys)"
        ) from None


def read(path: str) -> tuple[BodyFile, str]:
    """``(the body file's contents, the MJCF's path)``; a bare ``.xml``: every default."""
    _exists(path)
    if path.lower().endswith(".xml"):
        return BodyFile(model=os.path.basename(path)), os.path.abspath(path)
    spec = from_dict(BodyFile, _read_toml(path), prefix=f"{path}: ")
    if spec.model is None:
        raise UsageError(
            f'{path}: model is not set; allowed: model = "robot.xml", the MJCF\'s path '
            "relative to this file"
        )
    xml = os.path.abspath(os.path.join(os.path.dirname(path), spec.model))
    if not os.path.isfile(xml):
        raise UsageError(
            f"{path}: model={spec.model!r}: {xml} does not exist; allowed: the MJCF's path "
            "relative to this file"
        )
    return spec, xml


def digest(path: str) -> str:
    """SHA-256 of a body file and the MJCF it names (of the MJCF alone for a bare ``.xml``)."""
    _, xml = read(path)
    h = hashlib.sha256()
    for p in dict.fromkeys((os.path.abspath(path), xml)):  # a bare .xml once
        with open(p, "rb") as f:
            data = f.read()
        h.update(f"{os.path.basename(p)}\0{len(data)}\0".encode())
        h.update(data)
    return h.hexdigest()


def load(path: str) -> Body:
    """The body of a body file or bare MJCF ``path``, checked (one-line UsageErrors)."""
    return _load(os.path.abspath(path), path, digest(path))


@functools.cache
def _load(abspath: str, path: str, sha: str) -> Body:
    spec, xml = read(path)
    m = _compile(xml)
    morph, notes = morphology(spec, m, xml, name=spec.name or _stem(path), where=path)
    return Body(morph, sha, notes)


def _stem(path: str) -> str:
    return os.path.splitext(os.path.basename(path))[0]


def _compile(xml: str) -> mujoco.MjModel:
    with physics.captured_warnings():
        try:
            return mujoco.MjModel.from_xml_path(xml)
        except ValueError as e:
            first = " ".join(str(e).split())
            raise UsageError(f"{xml}: MuJoCo cannot compile it ({first}); fix the model") from None


def _names(m: mujoco.MjModel, kind, n: int) -> list[str]:
    return [mujoco.mj_id2name(m, kind, i) or f"#{i}" for i in range(n)]


def _listed(names: list[str]) -> str:
    more = f", ... ({len(names)} in all)" if len(names) > MAX_NAMES else ""
    return ", ".join(names[:MAX_NAMES]) + more


def _find(m, kind, n: int, name: str, key: str, where: str, what: str) -> int:
    """The id of the named element (``#k``: the k-th), else a UsageError listing the names."""
    names = _names(m, kind, n)
    if name in names:
        return names.index(name)
    allowed = _listed(names) if names else "none: the model has none"
    raise UsageError(f"{where}: {key}={name!r} is not {what} of the model; allowed: {allowed}")


def morphology(
    spec: BodyFile, m: mujoco.MjModel, xml: str, name: str, where: str
) -> tuple[physics.Morphology, tuple[str, ...]]:
    """The :class:`~cpgjax.physics.Morphology` of a body file's contents and its compiled
    model ``m`` (at ``xml``), with the notes for the user; UsageError naming ``where``."""
    act = mujoco.mjtObj.mjOBJ_ACTUATOR
    model = where if where.lower().endswith(".xml") else f"{where}: its model {xml}"
    if m.nu == 0:
        raise UsageError(
            f"{model} has no actuators; add an <actuator> section with a motor (and a ctrlrange) "
            "for each joint the controller drives"
        )
    unlimited = [n for n, lim in zip(_names(m, act, m.nu), m.actuator_ctrllimited, strict=True)
                 if not lim]  # fmt: skip
    if unlimited:
        raise UsageError(
            f"{model}: actuator(s) {_listed(unlimited)} have no ctrlrange; add "
            'ctrlrange="-1 1" to each (the controller\'s outputs are in [-1, 1])'
        )
    lo, hi = m.actuator_ctrlrange.T
    other = [n for n, a, b in zip(_names(m, act, m.nu), lo, hi, strict=True) if (a, b) != (-1, 1)]
    x_index, x_body, direction = _forward(spec.forward, m, where)
    bounds = tuple(_bound(b, m, where, i) for i, b in enumerate(spec.healthy.bounds))
    notes = []
    if other:
        notes.append(
            f"{name}: actuator(s) {_listed(other)} have a ctrlrange other than [-1, 1]: MuJoCo "
            "clamps the controller's outputs, in [-1, 1], to it (docs/bodies.md, Menagerie)"
        )
    if spec.gait.delayed is None:
        delayed, note = propose_gait(m, direction)
        notes.append(f"{name}: {note}; set [gait] delayed in a body file to choose")
    else:
        delayed = tuple(_find(m, act, m.nu, a, "gait.delayed", where, "an actuator")
                        for a in spec.gait.delayed)  # fmt: skip
        if len(set(delayed)) != len(delayed):
            raise UsageError(f"{where}: gait.delayed names an actuator twice; allowed: each once")
    r = spec.reward
    morph = physics.Morphology(
        name=name,
        xml_path=xml,
        frame_skip=spec.frame_skip,
        ctrl_cost_weight=r.ctrl_cost,
        forward_reward_weight=r.forward,
        reset_noise_scale=spec.reset_noise,
        x_index=x_index,
        gym_id=spec.gym_id,
        reset_qvel=spec.reset_qvel,
        healthy_reward=r.healthy,
        healthy_bounds=bounds,
        healthy_finite=spec.healthy.finite,
        terminate_when_unhealthy=spec.healthy.terminate,
        contact_cost_weight=r.contact_cost,
        contact_force_range=tuple(r.contact_force_range),
        x_body=x_body,
        delayed_outputs=tuple(sorted(delayed)),
    )
    return morph, tuple(notes)


def _forward(f: Forward, m: mujoco.MjModel, where: str) -> tuple[int, int | None, np.ndarray]:
    """``(x_index, x_body, direction of travel)`` of the body file's [forward] table."""
    free, slide = int(mujoco.mjtJoint.mjJNT_FREE), int(mujoco.mjtJoint.mjJNT_SLIDE)
    axis = AXES.index(f.axis)
    unit = np.eye(3)[axis]
    if f.body is not None and f.qpos is not None:
        raise UsageError(f"{where}: forward sets both body and qpos; allowed: one of them")
    if f.qpos is not None:
        if f.qpos >= m.nq:
            raise UsageError(
                f"{where}: forward.qpos={f.qpos} is out of range; allowed: 0..{m.nq - 1}"
            )
        joint = int(np.searchsorted(m.jnt_qposadr, f.qpos, side="right") - 1)
        d = _kinematics(m)
        along = d.xaxis[joint] if int(m.jnt_type[joint]) == slide else np.eye(3)[0]
        return f.qpos, None, along
    if f.body is not None:
        b = _find(m, mujoco.mjtObj.mjOBJ_BODY, m.nbody, f.body, "forward.body", where, "a body")
        first_free = m.njnt and int(m.jnt_type[0]) == free and int(m.jnt_bodyid[0]) == b
        if not first_free:
            root = _names(m, mujoco.mjtObj.mjOBJ_BODY, m.nbody)[m.jnt_bodyid[0]] if m.njnt else ""
            raise UsageError(
                f"{where}: forward.body={f.body!r} does not float on the model's first joint (a "
                f"free joint: its position is qpos[0:3]); allowed: forward.body = {root!r} where "
                "that joint is free, or forward.qpos = INDEX"
            )
        return axis, b, unit
    # default: the root body's position along the axis
    if m.njnt and int(m.jnt_type[0]) == free:
        return int(m.jnt_qposadr[0]) + axis, None, unit
    d = _kinematics(m)
    root = int(m.jnt_bodyid[0]) if m.njnt else -1
    for j in range(m.njnt):
        if int(m.jnt_bodyid[j]) == root and int(m.jnt_type[j]) == slide:
            if abs(d.xaxis[j] @ unit) > 1 - 1e-6:
                return int(m.jnt_qposadr[j]), None, unit
    raise UsageError(
        f"{where}: the root body has no free joint and no slide joint along {f.axis}, so "
        "cpgjax cannot tell forward motion; allowed: forward.qpos = INDEX (the qpos entry "
        "rewarded), or a model whose first joint is free"
    )


def _bound(b: BoundSpec, m: mujoco.MjModel, where: str, i: int) -> physics.Bound:
    key = f"healthy.bounds[{i}]"
    if b.joint is not None:
        j = _find(m, mujoco.mjtObj.mjOBJ_JOINT, m.njnt, b.joint, f"{key}.joint", where, "a joint")
        if int(m.jnt_type[j]) not in (int(mujoco.mjtJoint.mjJNT_HINGE),
                                      int(mujoco.mjtJoint.mjJNT_SLIDE)):  # fmt: skip
            raise UsageError(
                f"{where}: {key}.joint={b.joint!r} has more than one qpos entry; allowed: a "
                f"hinge or slide joint, or {key}.qpos = INDEX (this joint's start at "
                f"{int(m.jnt_qposadr[j])})"
            )
        index = int(m.jnt_qposadr[j])
    else:
        index = int(b.qpos)
        if index >= m.nq:
            raise UsageError(f"{where}: {key}.qpos={index} is out of range; allowed: 0..{m.nq - 1}")
    low = float("-inf") if b.low is None else b.low
    high = float("inf") if b.high is None else b.high
    return physics.Bound(index, low, high, inclusive=b.inclusive)


def _kinematics(m: mujoco.MjModel) -> mujoco.MjData:
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    return d


def legs(m: mujoco.MjModel) -> dict[int, list[int]]:
    """Each leg (a child body of the root body) and the actuators of joints in its subtree,
    in actuator order.  The root body is the body of the model's first joint."""
    if not m.njnt:
        return {}
    root = int(m.jnt_bodyid[0])
    by_joint = (int(mujoco.mjtTrn.mjTRN_JOINT), int(mujoco.mjtTrn.mjTRN_JOINTINPARENT))
    out: dict[int, list[int]] = {}
    for a in range(m.nu):
        if int(m.actuator_trntype[a]) not in by_joint:
            continue
        b = int(m.jnt_bodyid[m.actuator_trnid[a, 0]])
        while b != 0 and int(m.body_parentid[b]) != root:
            b = int(m.body_parentid[b])
        if b not in (0, root):
            out.setdefault(b, []).append(a)
    return out


def propose_gait(m: mujoco.MjModel, direction=(1.0, 0.0, 0.0)) -> tuple[tuple[int, ...], str]:
    """``(delayed actuators, what was proposed, in words)`` from the model's legs (:func:`legs`).

    Each leg's place is its subtree's centre of mass at ``qpos0`` relative to the legs'
    mean; left is up x ``direction``.  On each side the legs are ranked front to back and
    every other one is delayed, the right side starting one later: left against right for
    two legs, the diagonal pairs (a trot) for four, tripods for six.  Legs on the
    mid-plane (a planar model: Half Cheetah, Walker2d) alternate in actuator order.
    """
    found = legs(m)
    if len(found) < 2:
        return (), (
            f"gait: {len(found)} leg(s) found (child bodies of the root body with actuated "
            "joints), so no actuator reads the delayed kernels"
        )
    d = _kinematics(m)
    f = np.asarray(direction, float) * np.array([1.0, 1.0, 0.0])
    f = f / np.linalg.norm(f) if np.linalg.norm(f) > 1e-9 else np.array([1.0, 0.0, 0.0])
    left = np.cross([0.0, 0.0, 1.0], f)
    pos = np.array([d.subtree_com[b] for b in found])
    pos = pos - pos.mean(axis=0)
    eps = 1e-6 * max(1.0, float(m.stat.extent))
    sides: dict[int, list[int]] = {0: [], 1: [], 2: []}  # left, right, mid-plane
    for i, p in enumerate(pos):
        lateral = float(p @ left)
        sides[0 if lateral > eps else 1 if lateral < -eps else 2].append(i)
    delayed_legs = []
    for side, members in sides.items():
        order = members if side == 2 else sorted(members, key=lambda i: -float(pos[i] @ f))
        delayed_legs += [i for rank, i in enumerate(order) if (rank + (side == 1)) % 2 == 1]
    bodies = list(found)
    names = _names(m, mujoco.mjtObj.mjOBJ_BODY, m.nbody)
    acts = _names(m, mujoco.mjtObj.mjOBJ_ACTUATOR, m.nu)
    delayed = tuple(sorted(a for i in delayed_legs for a in found[bodies[i]]))
    which = ", ".join(names[bodies[i]] for i in sorted(delayed_legs))
    return delayed, (
        f"gait proposed from the model: {len(found)} legs; legs {which} read the delayed "
        f"kernels (actuators {', '.join(acts[a] for a in delayed)})"
    )


def describe(path: str) -> list[str]:
    """The lines the command line shows for a body: what it is, and what was proposed."""
    body = load(path)
    m = body.morph
    nq, nv, nu = m.sizes
    forward = (
        f"qpos[{m.x_index}]" if m.x_body is None else f"body #{m.x_body} along {AXES[m.x_index]}"
    )
    ends = "ends when unhealthy" if m.terminate_when_unhealthy else "no termination"
    return [
        f"body: {path} ({m.xml_path}; {nu} actuators, nq {nq}; forward: {forward}; {ends}; "
        f"SHA-256 {body.digest[:12]})",
        *body.notes,
    ]
