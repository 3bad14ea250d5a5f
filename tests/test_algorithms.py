import functools
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from cpgjax.algorithms import ea, pibb, summarise


def sphere(theta, key, set_index=None, fresh=None):
    """Toy fitness (higher is better), with a little evaluation noise."""
    return -jnp.sum((theta - 1.0) ** 2, axis=-1) + 0.01 * jax.random.normal(key, theta.shape[:1])


def test_mutation_changes_exactly_ten_percent():
    cfg = ea.EAConfig()
    assert cfg.n_mutated(160) == 16 and cfg.n_mutated(120) == 12
    parents = jnp.zeros((50, 160))
    children = np.asarray(ea.mutate(jax.random.key(0), parents, 16, 0.01))
    assert np.all((children != 0).sum(axis=1) == 16)
    changed = children[children != 0]
    assert abs(changed.std() - 0.01) < 0.001
    # different children mutate different entries
    assert len({tuple(np.nonzero(r)[0]) for r in children}) == 50


def test_truncation_keeps_the_best_and_ranks_nan_last():
    pop = jnp.arange(5.0)[:, None]
    f = jnp.array([3.0, jnp.nan, 7.0, -1.0, 7.0])
    kept, kf = ea.truncate(pop, f, 3)
    np.testing.assert_array_equal(np.asarray(kept[:, 0]), [2.0, 4.0, 0.0])  # stable on ties
    np.testing.assert_array_equal(np.asarray(kf), [7.0, 7.0, 3.0])
    kept, kf = ea.truncate(pop, f, 5)
    assert np.isnan(np.asarray(kf)[-1]) and float(kept[-1, 0]) == 1.0


@pytest.mark.parametrize(
    "f,expect",
    [
        ([-3.0, -1.0, -2.0], [0.0, 2 / 3, 1 / 3]),  # all negative: shift by the minimum
        ([5.0, 5.0, 5.0], [1 / 3, 1 / 3, 1 / 3]),  # all equal: uniform
        ([1.0, float("nan"), 3.0], [0.0, 0.0, 1.0]),  # NaN never selected
        ([float("nan"), 2.0, float("nan")], [0.0, 1.0, 0.0]),  # one finite
        ([float("nan")] * 3, [1 / 3, 1 / 3, 1 / 3]),  # nothing finite: uniform
        ([0.0, 1.0, 3.0], [0.0, 0.25, 0.75]),
    ],
)
def test_roulette_probabilities(f, expect):
    p = np.asarray(ea.roulette_probabilities(jnp.array(f)))
    np.testing.assert_allclose(p, expect, atol=1e-7)


def test_roulette_never_selects_nan():
    f = jnp.array([jnp.nan, -5.0, jnp.nan, -4.0, -4.5])
    idx = np.asarray(ea.roulette_select(jax.random.key(1), f, 10_000))
    counts = np.bincount(idx, minlength=5)
    assert counts[0] == counts[2] == 0 and counts[1] == 0
    np.testing.assert_allclose(counts[3] / counts[4], 1.0 / 0.5, rtol=0.1)


def test_pibb_weights_hand_worked():
    p = np.asarray(pibb.weights(jnp.array([0.0, 1.0, 2.0]), 10.0))
    s = np.array([1.0, math.exp(5), math.exp(10)])
    np.testing.assert_allclose(p, s / s.sum(), rtol=1e-6)
    np.testing.assert_allclose(np.asarray(pibb.weights(jnp.array([4.0, 4.0]), 10.0)), [0.5, 0.5])
    np.testing.assert_allclose(
        np.asarray(pibb.weights(jnp.array([1.0, jnp.nan, 0.0]), 10.0)),
        [math.exp(10) / (1 + math.exp(10)), 0.0, 1 / (1 + math.exp(10))],
        rtol=1e-6,
    )
    assert np.all(np.asarray(pibb.weights(jnp.array([jnp.nan, jnp.nan]), 10.0)) == 0)


def test_pibb_update_hand_worked():
    cfg = pibb.PIBBConfig(n_rollouts=3, sigma0=0.5, decay=0.9, h=10.0)
    alg = pibb.make(cfg, lambda k: jnp.zeros(4), theta0=jnp.zeros(4))
    state = alg.start(jax.random.key(0), sphere)
    key = jax.random.key(3)
    new, metrics = alg.step(state, key, sphere)
    k_eps, k_eval = jax.random.split(key)
    eps = 0.5 * np.asarray(jax.random.normal(k_eps, (3, 4)))
    f = np.asarray(sphere(jnp.asarray(eps), k_eval))
    s = np.exp(10 * (f - f.min()) / (f.max() - f.min()))
    np.testing.assert_allclose(np.asarray(new.theta), (s / s.sum()) @ eps, rtol=1e-5, atol=1e-7)
    assert float(new.sigma) == pytest.approx(0.45)
    assert float(metrics.best) == pytest.approx(f.max(), rel=1e-6)
    assert float(metrics.mean) == pytest.approx(f.mean(), rel=1e-5)


def test_summarise_ignores_nan():
    m = summarise(jnp.array([1.0, jnp.nan, 3.0]))
    assert float(m.best) == 3.0 and float(m.mean) == 2.0 and int(m.evaluations) == 3
    m = summarise(jnp.array([jnp.nan, jnp.nan]))
    assert np.isnan(float(m.best)) and np.isnan(float(m.mean))


def _run(alg, gens, key=0):
    state = alg.start(jax.random.key(key), sphere)
    keys = jax.random.split(jax.random.key(key + 1), gens)
    step = functools.partial(alg.step, fitness=sphere)
    return jax.jit(lambda s, k: jax.lax.scan(step, s, k))(state, keys)


def test_ea_learns_the_sphere_and_scan_equals_loop():
    alg = ea.make(ea.EAConfig(mutation_sigma=0.1), lambda k: jax.random.normal(k, (8,)))
    state, m = _run(alg, 300)
    assert float(m.best[-1]) > float(m.best[0]) + 5.0
    assert float(m.best[-1]) > -0.5
    # a Python loop over the jitted step gives the same numbers as lax.scan
    s = alg.start(jax.random.key(0), sphere)
    step = jax.jit(functools.partial(alg.step, fitness=sphere))
    for k in jax.random.split(jax.random.key(1), 300):
        s, _ = step(s, k)
    np.testing.assert_allclose(np.asarray(s.population), np.asarray(state.population), rtol=1e-6)


def test_ea_population_stays_sorted_and_sized():
    alg = ea.make(ea.EAConfig(pop_size=6, n_children=4), lambda k: jax.random.normal(k, (5,)))
    state, m = _run(alg, 5)
    f = np.asarray(state.fitness)
    assert state.population.shape == (6, 5) and np.all(np.diff(f) <= 0)
    assert np.all(np.asarray(m.evaluations) == 10)


def test_pibb_learns_the_sphere():
    alg = pibb.make(pibb.PIBBConfig(sigma0=0.3, decay=0.99), lambda k: jnp.zeros(8))
    state, m = _run(alg, 300)
    assert float(sphere(state.theta[None], jax.random.key(9))[0]) > -0.5
    assert float(m.best[-1]) > float(m.best[0]) + 4.0


@pytest.mark.parametrize(
    "make,kwargs",
    [
        (ea.EAConfig, dict(pop_size=0)),
        (ea.EAConfig, dict(mutation_fraction=1.5)),
        (ea.EAConfig, dict(mutation_sigma=-1.0)),
        (pibb.PIBBConfig, dict(n_rollouts=0)),
        (pibb.PIBBConfig, dict(decay=0.0)),
        (pibb.PIBBConfig, dict(sigma0=-0.1)),
    ],
)
def test_bad_algorithm_config(make, kwargs):
    with pytest.raises(ValueError, match="allowed"):
        make(**kwargs)


def test_ea_individuals_keep_their_cpg_set():
    # fitness depends on the set: survivors must be re-evaluated on the set they were born with
    seen = []

    def fitness(theta, key, set_index=None, fresh=None):
        seen.append((set_index, fresh))
        bonus = 0.0 if set_index is None else 10.0 * set_index
        return -jnp.sum(theta**2, axis=1) + bonus

    cfg = ea.EAConfig(pop_size=4, n_children=4)
    alg = ea.make(cfg, lambda k: jax.random.normal(k, (3,)), n_sets=3)
    state = alg.start(jax.random.key(0), fitness)
    assert state.sets.shape == (4,) and bool(jnp.all(seen[0][1]))  # all new at init
    for g in range(5):
        q = alg.ask(state, jax.random.key(g + 1))
        np.testing.assert_array_equal(q.set_index[:4], state.sets)  # parents keep theirs
        np.testing.assert_array_equal(q.fresh, [False] * 4 + [True] * 4)
        state, _ = alg.tell(state, q, fitness(q.candidates, q.key, q.set_index, q.fresh))
        order = np.argsort(-np.asarray(fitness(q.candidates, q.key, q.set_index)), kind="stable")
        np.testing.assert_array_equal(state.sets, np.asarray(q.set_index)[order[:4]])
    assert len(set(np.asarray(state.sets).tolist())) >= 1
    # without per-individual sets the state carries none and asks for none
    plain = ea.make(cfg, lambda k: jax.random.normal(k, (3,)))
    s = plain.start(jax.random.key(0), fitness)
    assert s.sets is None and plain.ask(s, jax.random.key(1)).set_index is None
