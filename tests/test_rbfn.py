import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from cpgjax import cpg, rbfn


def test_fixed_centres_lie_on_one_nominal_period():
    c = np.asarray(rbfn.fixed_centres())
    assert c.shape == (20, 2)
    phi, alpha = cpg.PARAMETER_SETS["nominal"]
    cycle = np.asarray(cpg.trajectory(jnp.float32(phi), jnp.float32(alpha), 3000))[1000:]
    dist = np.min(np.linalg.norm(c[:, None] - cycle[None], axis=-1), axis=1)
    assert dist.max() < 0.02  # on the limit cycle (the cycle is sampled every step)
    ang = np.unwrap(np.arctan2(c[:, 1], c[:, 0]))
    assert np.all(np.diff(ang) * np.sign(ang[-1] - ang[0]) > 0)  # ordered in time
    assert 2 * math.pi * 0.85 < abs(ang[-1] - ang[0]) < 2 * math.pi  # one period, no overlap


def test_param_counts_and_init_distribution():
    assert rbfn.num_params(rbfn.RBFNConfig()) == 160
    assert rbfn.num_params(rbfn.RBFNConfig(learn_centres=False)) == 120
    p = rbfn.init(jax.random.key(0), rbfn.RBFNConfig(n_kernels=2000))
    w = np.asarray(p.weights)
    assert abs(w.mean() + 1) < 0.05 and abs(w.std() - 1) < 0.05
    assert np.abs(np.asarray(p.centres)).max() <= rbfn.centre_bound() + 1e-6
    assert rbfn.init(jax.random.key(0), rbfn.RBFNConfig(learn_centres=False)).centres is None


def test_weight_std_draws_small_weights_from_the_same_draw_and_keeps_the_centres():
    paper = rbfn.init(jax.random.key(4), rbfn.RBFNConfig())
    small = rbfn.init(jax.random.key(4), rbfn.RBFNConfig(weight_std=0.1))
    np.testing.assert_array_equal(np.asarray(small.centres), np.asarray(paper.centres))
    z = np.asarray(paper.weights) + 1.0  # the paper's weights: -1 + 1 * z
    np.testing.assert_allclose(np.asarray(small.weights), 0.1 * z, rtol=1e-6, atol=1e-6)
    assert rbfn.RBFNConfig().weight_std is None  # the paper's init by default


def test_hand_worked_kernel_and_action():
    cfg = rbfn.RBFNConfig(n_kernels=1, n_outputs=2, delayed_outputs=(1,))
    p = rbfn.Params(weights=jnp.array([[2.0], [-0.5]]), centres=jnp.array([[0.1, 0.2]]))
    s = cpg.Signal(current=jnp.array([[0.3, 0.2]]), delayed=jnp.array([[0.1, 0.0]]))
    a = np.asarray(rbfn.actions(p, s, cfg))[0]
    k_now = math.exp(-25 * (0.2**2 + 0.0**2))
    k_late = math.exp(-25 * (0.0**2 + 0.2**2))
    np.testing.assert_allclose(a, [math.tanh(2 * k_now), math.tanh(-0.5 * k_late)], rtol=1e-6)


def test_delayed_switch_routes_front_legs():
    tab = cpg.set_table()
    s = cpg.set_signal(jax.random.key(1), tab, 0, 100)
    p = rbfn.init(jax.random.key(2))
    on = np.asarray(rbfn.actions(p, s, rbfn.RBFNConfig()))
    off = np.asarray(rbfn.actions(p, s, rbfn.RBFNConfig(delayed_kernels=False)))
    np.testing.assert_array_equal(on[:, :3], off[:, :3])
    swapped = np.asarray(rbfn.actions(p, cpg.Signal(s.delayed, s.delayed), rbfn.RBFNConfig()))
    np.testing.assert_array_equal(on[:, 3:], swapped[:, 3:])
    assert not np.allclose(on[:, 3:], off[:, 3:])
    # anti-phase: front legs lag the back legs by 17 steps
    np.testing.assert_allclose(on[17:, 3:], off[:-17, 3:], atol=1e-6)


def test_actions_bounded_shaped_deterministic():
    tab = cpg.set_table()
    keys = jax.random.split(jax.random.key(0), 4)
    sig = cpg.batch_signal(keys, tab, jnp.array([0, 1, 2, 0]), 300, 0.05)
    p = rbfn.init(jax.random.key(5))
    f = jax.jit(jax.vmap(rbfn.actions, in_axes=(None, 0)))
    a, b = np.asarray(f(p, sig)), np.asarray(f(p, sig))
    assert a.shape == (4, 300, 6)
    assert np.all(np.abs(a) <= 1.0)
    np.testing.assert_array_equal(a, b)


def test_clip_centres():
    p = rbfn.Params(jnp.zeros((6, 2)), jnp.array([[5.0, -5.0], [0.1, 0.2]]))
    c = np.asarray(rbfn.clip_centres(p).centres)
    b = rbfn.centre_bound()
    np.testing.assert_allclose(c, [[b, -b], [0.1, 0.2]], rtol=1e-6)


@pytest.mark.parametrize(
    "kwargs", [dict(n_kernels=0), dict(gamma=0.0), dict(delayed_outputs=(6,)), dict(init_std=-1.0)]
)
def test_bad_config(kwargs):
    with pytest.raises(ValueError, match="allowed"):
        rbfn.RBFNConfig(**kwargs)
