"""Gymnasium's HalfCheetah-v5 (paper Sec. III.E): model, reward and reset.

The model is the ``half_cheetah.xml`` that the gymnasium package ships (6 hinge
actuators; timestep 0.01, frame skip 5, so an environment step is 0.05 s).  The reward
per step is ``(x_after - x_before) / dt - 0.1 |a|^2``; episodes never terminate early.
Reset: ``qpos = init_qpos + U(-0.1, 0.1)``, ``qvel = 0.1 N(0, 1)``.
"""

from __future__ import annotations

import jax

from cpgjax import physics
from cpgjax.morphologies import HALF_CHEETAH


def episode_return(
    actions, qpos0, qvel0, *, backend: str = "auto", options=physics.EngineOptions()
) -> jax.Array:
    """HalfCheetah-v5 return of open-loop episodes: ``[B, T, 6], [B, 9], [B, 9] -> [B]``."""
    return physics.episode_return(
        actions, qpos0, qvel0, morph=HALF_CHEETAH, backend=backend, options=options
    )


def reset_state(keys: jax.Array) -> tuple[jax.Array, jax.Array]:
    """Gymnasium's reset distribution for a batch of keys: ``([B, 9], [B, 9])``."""
    return jax.vmap(lambda k: physics.reset_state(k, HALF_CHEETAH))(keys)
