"""One contract for every registered strategy (the paper's two and evosax's baselines)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from cpgjax import runner, trainer
from cpgjax.algorithms import registry

DIM = 12


def noisy_sphere(theta, key, set_index=None, fresh=None):
    """Higher is better; a candidate far out (theta[0] > 3) 'diverges' and returns NaN."""
    f = -jnp.sum((theta - 0.5) ** 2, axis=-1) + 0.01 * jax.random.normal(key, theta.shape[:1])
    return jnp.where(theta[:, 0] > 3.0, jnp.nan, f)


def build(name):
    s = registry.STRATEGIES[name]
    if not s.available():
        pytest.skip(f"{name} needs {s.requires}")
    config = trainer.TrainConfig("nominal", name, backend="mujoco")
    b = registry.Build(
        config, noisy_sphere, lambda k: jax.random.normal(k, (DIM,)) - 1.0, lambda t: t, 0, DIM
    )
    return s.make(b)


def generations(alg, state, first, n):
    keys = jnp.stack([jax.random.fold_in(jax.random.key(7), g) for g in range(first, first + n)])

    def body(s, k):
        s, m = alg.step(s, k)
        return s, m.best

    return jax.jit(lambda s: jax.lax.scan(body, s, keys))(state)


@pytest.mark.parametrize("name", list(registry.STRATEGIES))
def test_strategy_contract(name):
    alg = build(name)
    s0 = alg.init(jax.random.key(0))
    start = float(noisy_sphere(alg.best(s0)[None], jax.random.key(1))[0])
    s_a, best_a = generations(alg, s0, 0, 60)
    s_b, best_b = generations(alg, s0, 0, 60)
    # deterministic for a key
    np.testing.assert_array_equal(np.asarray(best_a), np.asarray(best_b))
    np.testing.assert_array_equal(np.asarray(alg.best(s_a)), np.asarray(alg.best(s_b)))
    # resumes exactly: 30 + 30 generations are the 60
    s_half, _ = generations(alg, s0, 0, 30)
    s_rest, best_rest = generations(alg, s_half, 30, 30)
    np.testing.assert_array_equal(np.asarray(best_rest), np.asarray(best_a)[30:])
    np.testing.assert_array_equal(np.asarray(alg.best(s_rest)), np.asarray(alg.best(s_a)))
    # improves, and never selects a NaN candidate
    final = alg.best(s_a)
    assert np.all(np.isfinite(np.asarray(final)))
    end = float(noisy_sphere(final[None], jax.random.key(1))[0])
    assert end > start + 0.5 * abs(start), (start, end)


@pytest.mark.parametrize("name", [n for n in registry.STRATEGIES if n not in registry.PAPER])
def test_baseline_trains_on_real_physics_and_resumes(name, tmp_path):
    if not registry.STRATEGIES[name].available():
        pytest.skip("evosax is not installed")
    config = trainer.TrainConfig("alternating_noisy", name, generations=3, steps=10, backend="mujoco")
    whole = runner.run(config, [0], tmp_path / "a", chunk=1, progress=False)
    with pytest.raises(runner.Interrupted):
        runner.run(config, [0], tmp_path / "b", chunk=1, progress=False, stop_after=2)
    resumed = runner.run(config, [0], tmp_path / "b", chunk=1, progress=False, resume=True)
    np.testing.assert_array_equal(whole.best, resumed.best)
    np.testing.assert_array_equal(whole.best_params, resumed.best_params)
    assert whole.best_params.shape == (1, 120)  # fixed centres, like PI^BB
    assert whole.env_steps[-1] == 3 * 20 * 10  # 20 episodes a generation: Algorithm 1's budget


def test_unknown_and_unavailable_strategy(monkeypatch):
    with pytest.raises(ValueError, match="unknown algorithm 'cma'; allowed: ea, pibb, open_es"):
        registry.get("cma")
    monkeypatch.setattr(registry.Strategy, "available", lambda self: self.requires is None)
    with pytest.raises(ValueError, match=r"needs the evosax package: pip install 'cpgjax\[strategies\]'"):
        registry.get("snes")
