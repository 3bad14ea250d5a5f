"""Gymnasium's HalfCheetah-v5 (paper Sec. III.E): model, reward and reset.

The model is the ``half_cheetah.xml`` that the gymnasium package ships (6 hinge
actuators; timestep 0.01, frame skip 5, so an environment step is 0.05 s).  The reward
per step is ``(x_after - x_before) / dt - 0.1 |a|^2``; episodes never terminate early.
Reset: ``qpos = init_qpos + U(-0.1, 0.1)``, ``qvel = 0.1 N(0, 1)``.
"""

from __future__ import annotations

import os

import jax

from cpgjax import physics


def _xml_path() -> str:
    import gymnasium

    return os.path.join(
        os.path.dirname(gymnasium.__file__), "envs", "mujoco", "assets", "half_cheetah.xml"
    )


HALF_CHEETAH = physics.Morphology(
    name="half_cheetah",
    xml_path=_xml_path(),
    frame_skip=5,
    ctrl_cost_weight=0.1,
    forward_reward_weight=1.0,
    reset_noise_scale=0.1,
    x_index=0,
)


def episode_return(actions, qpos0, qvel0, *, backend: str = "auto") -> jax.Array:
    """HalfCheetah-v5 return of open-loop episodes: ``[B, T, 6], [B, 9], [B, 9] -> [B]``."""
    return physics.episode_return(actions, qpos0, qvel0, morph=HALF_CHEETAH, backend=backend)


def reset_state(keys: jax.Array) -> tuple[jax.Array, jax.Array]:
    """Gymnasium's reset distribution for a batch of keys: ``([B, 9], [B, 9])``."""
    return jax.vmap(lambda k: physics.reset_state(k, HALF_CHEETAH))(keys)
