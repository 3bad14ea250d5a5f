"""A seed's numbers do not depend on how many seeds train with it (vmap width).

XLA:CPU fused the motor layer's ``tanh(k @ w.T)`` into one YNNPACK kernel at some batch
widths only, which rounded ``tanh`` differently: actions 1 ulp apart at width 1 and 3,
and PI^BB runs (whose update is continuous in the returns) drifted apart.  Here one
seed's kernel values (candidates x steps x 20) reach 4096, as in every 1000-step run;
see :func:`cpgjax.rbfn.motor` for the smaller batches.
"""

import dataclasses
import functools

import jax
import numpy as np
import pytest

from cpgjax import evaluate, experiments, trainer

STEPS = 30
WIDE = [0, 1, 2]


def cfg(strategy: str):
    return experiments.get("alternating_noisy").config(
        strategy, generations=2, steps=STEPS, backend="mujoco"
    )


@pytest.mark.parametrize("delayed", [True, False])
def test_actions_do_not_depend_on_the_seed_batch(delayed):
    ec = cfg("pibb").eval_config
    ec = dataclasses.replace(ec, network=dataclasses.replace(ec.network, delayed_kernels=delayed))
    acts = jax.jit(jax.vmap(lambda th, k: evaluate.episodes(ec, th, k).actions))
    keys = jax.random.split(jax.random.key(0), len(WIDE))
    init = jax.vmap(functools.partial(evaluate.init_theta, config=ec))
    theta = jax.vmap(lambda k: init(jax.random.split(k, 10)))(keys)
    wide = np.asarray(acts(theta, keys))
    for s in WIDE:
        alone = np.asarray(acts(theta[s : s + 1], keys[s : s + 1]))[0]
        np.testing.assert_array_equal(alone, wide[s])


def test_seed_alone_equals_seed_in_a_batch():
    group = trainer.make_group([cfg("pibb"), cfg("ea")])  # one compile per width for both
    batch = jax.tree_util.tree_leaves(group.train(WIDE))
    for s in WIDE:
        alone = jax.tree_util.tree_leaves(group.train([s]))
        for a, b in zip(alone, batch, strict=True):
            np.testing.assert_array_equal(np.asarray(a)[0], np.asarray(b)[s])
