"""The bodies cpgjax trains: Gymnasium's Half Cheetah, Ant and Walker2d (v5), as configs.

Each :class:`~cpgjax.physics.Morphology` names the model file that the gymnasium package
ships, the frame skip, the reward terms, the termination rule and the reset distribution
of the Gymnasium environment of the same name, and which actuators read the CPG's
half-period-delayed kernels (the gait):

============ ============== ===== ============================ ===========================
name         Gymnasium      nu    per step                     delayed outputs (gait)
============ ============== ===== ============================ ===========================
half_cheetah HalfCheetah-v5 6     dx/dt - 0.1 |a|^2            front leg (3, 4, 5): bound
ant          Ant-v5         8     dx/dt + 1 - 0.5 |a|^2        legs 2 and 4 (0, 1, 4, 5):
                                  - 5e-4 |clip(cfrc_ext)|^2;   trot, diagonal pairs in
                                  ends when z leaves [0.2, 1]  antiphase
walker2d     Walker2d-v5    6     dx/dt + 1 - 1e-3 |a|^2;      left leg (3, 4, 5):
                                  ends when z leaves (0.8, 2)  alternating legs
                                  or the angle leaves (-1, 1)
============ ============== ===== ============================ ===========================

Ant's actuators are ordered hip/ankle of legs 4, 1, 2, 3 (``ant.xml``); legs 1 and 3,
and 2 and 4, are diagonal pairs.  Ant reads x from the torso's ``xpos``, as Gymnasium
does, Half Cheetah and Walker2d from ``qpos[0]``.

Any other MuJoCo model is a body file or a bare MJCF path (:mod:`cpgjax.bodyfile`,
docs/bodies.md); :func:`get` takes either.
"""

from __future__ import annotations

import os

from cpgjax.physics import Bound, Morphology


def asset(name: str) -> str:
    """Path of a model file in the gymnasium package's MuJoCo assets."""
    import gymnasium

    return os.path.join(os.path.dirname(gymnasium.__file__), "envs", "mujoco", "assets", name)


HALF_CHEETAH = Morphology(
    name="half_cheetah",
    xml_path=asset("half_cheetah.xml"),
    frame_skip=5,
    ctrl_cost_weight=0.1,
    reset_noise_scale=0.1,
    gym_id="HalfCheetah-v5",
    delayed_outputs=(3, 4, 5),
)

ANT = Morphology(
    name="ant",
    xml_path=asset("ant.xml"),
    frame_skip=5,
    ctrl_cost_weight=0.5,
    reset_noise_scale=0.1,
    gym_id="Ant-v5",
    healthy_reward=1.0,
    healthy_bounds=(Bound(2, 0.2, 1.0, inclusive=True),),
    healthy_finite=True,
    terminate_when_unhealthy=True,
    contact_cost_weight=5e-4,
    contact_force_range=(-1.0, 1.0),
    x_body=1,  # the torso
    delayed_outputs=(0, 1, 4, 5),
)

WALKER2D = Morphology(
    name="walker2d",
    xml_path=asset("walker2d_v5.xml"),
    frame_skip=4,
    ctrl_cost_weight=1e-3,
    reset_noise_scale=5e-3,
    gym_id="Walker2d-v5",
    reset_qvel="uniform",
    healthy_reward=1.0,
    healthy_bounds=(Bound(1, 0.8, 2.0), Bound(2, -1.0, 1.0)),
    terminate_when_unhealthy=True,
    delayed_outputs=(3, 4, 5),
)

MORPHOLOGIES: dict[str, Morphology] = {m.name: m for m in (HALF_CHEETAH, ANT, WALKER2D)}


def get(name: str) -> Morphology:
    """The named morphology, or the body of a body file or MJCF path
    (:mod:`cpgjax.bodyfile`); else a one-line ValueError listing what is allowed."""
    from cpgjax import bodyfile

    if name in MORPHOLOGIES:
        return MORPHOLOGIES[name]
    if bodyfile.is_path(name):
        return bodyfile.load(name).morph
    raise ValueError(
        f"unknown morphology {name!r}; allowed: {', '.join(MORPHOLOGIES)}, or the path of a "
        "body file (.toml) or MJCF model (.xml)"
    )
