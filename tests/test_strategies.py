"""One contract for every registered strategy (the paper's two and evosax's baselines)."""

import dataclasses
import functools
import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from cpgjax import experiments, fields, run
from cpgjax.algorithms import Algorithm, Ask, registry, summarise
from cpgjax.config import Execution

DIM = 12


def noisy_sphere(theta, key, set_index=None, fresh=None):
    """Higher is better; a candidate far out (theta[0] > 3) 'diverges' and returns NaN."""
    f = -jnp.sum((theta - 0.5) ** 2, axis=-1) + 0.01 * jax.random.normal(key, theta.shape[:1])
    return jnp.where(theta[:, 0] > 3.0, jnp.nan, f)


def build(name):
    s = registry.STRATEGIES[name]
    if not s.available():
        pytest.skip(f"{name} needs {s.requires}")
    b = registry.Build(lambda k: jax.random.normal(k, (DIM,)) - 1.0, lambda t: t, 0, DIM)
    return s.make(s.settings(), b)


def scanner(alg):
    """``run(state, first, n)``: generations ``first .. first + n - 1`` under one lax.scan."""

    @functools.partial(jax.jit, static_argnums=2)
    def run(state, first, n):
        keys = jax.vmap(lambda g: jax.random.fold_in(jax.random.key(7), g))(first + jnp.arange(n))

        def body(s, k):
            s, m = alg.step(s, k, noisy_sphere)
            return s, m.best

        return jax.lax.scan(body, state, keys)

    return run


@pytest.mark.parametrize("name", list(registry.STRATEGIES))
def test_strategy_contract(name):
    alg = build(name)
    s0 = alg.start(jax.random.key(0), noisy_sphere)
    start = float(noisy_sphere(alg.best(s0)[None], jax.random.key(1))[0])
    run = scanner(alg)
    s_a, best_a = run(s0, 0, 60)
    s_b, best_b = run(s0, 0, 60)
    # deterministic for a key
    np.testing.assert_array_equal(np.asarray(best_a), np.asarray(best_b))
    np.testing.assert_array_equal(np.asarray(alg.best(s_a)), np.asarray(alg.best(s_b)))
    # resumes exactly: 30 + 30 generations are the 60
    s_half, _ = run(s0, 0, 30)
    s_rest, best_rest = run(s_half, 30, 30)
    np.testing.assert_array_equal(np.asarray(best_rest), np.asarray(best_a)[30:])
    np.testing.assert_array_equal(np.asarray(alg.best(s_rest)), np.asarray(alg.best(s_a)))
    # improves, and never selects a NaN candidate
    final = alg.best(s_a)
    assert np.all(np.isfinite(np.asarray(final)))
    end = float(noisy_sphere(final[None], jax.random.key(1))[0])
    assert end > start + 0.5 * abs(start), (start, end)


def test_baselines_train_on_real_physics_together_and_resume(resumes_exactly):
    # two evosax states of different kinds (an optax optimiser's; CMA's) through checkpoints
    names = ["open_es", "sep_cma_es"]
    if not all(registry.STRATEGIES[n].available() for n in names):
        pytest.skip("evosax is not installed")
    configs = [
        experiments.config("alternating_noisy", n, generations=3, steps=10, backend="mujoco")
        for n in names
    ]
    whole, _ = resumes_exactly(configs, 2, execution=Execution(chunk=1))
    for w in whole:
        assert w.best_params.shape == (1, 120)  # fixed centres, like PI^BB
        assert w.env_steps[-1] == 3 * 20 * 10  # 20 episodes a generation: Algorithm 1's
        assert np.all(np.isfinite(w.best))


def test_unknown_and_unavailable_strategy(monkeypatch):
    with pytest.raises(ValueError, match="unknown algorithm 'cma'; allowed: ea, pibb, open_es"):
        registry.get("cma")
    monkeypatch.setattr(registry.Strategy, "available", lambda self: self.requires is None)
    with pytest.raises(ValueError, match=r"needs the evosax package: pip install 'cpgjax\["):
        registry.get("snes")


# -- a new strategy is one module and one registry line ---------------------------------------


@dataclasses.dataclass(frozen=True)
class HillSettings(fields.Checked):
    """A throwaway strategy's own settings."""

    step: float = fields.setting(0.3, "std of the one candidate's perturbation", low=0.0, high=10.0)
    tries: int = fields.setting(4, "candidates per generation", low=1, high=100)


def _hill(settings: HillSettings, b: registry.Build) -> Algorithm:
    """Keep the best of ``tries`` perturbations of the current point (a test strategy)."""

    def init(key):
        return (b.init_theta(key), jnp.float32(-jnp.inf))

    def ask(state, key):
        k_eps, k_eval = jax.random.split(key)
        eps = settings.step * jax.random.normal(k_eps, (settings.tries, state[0].shape[0]))
        return Ask(state[0] + eps, k_eval)

    def tell(state, q, f):
        i = jnp.argmax(jnp.where(jnp.isnan(f), -jnp.inf, f))
        return (q.candidates[i], f[i]), summarise(f)

    return Algorithm("hill", init, ask, tell, lambda s: s[0], settings.tries)


def test_a_new_strategy_with_its_own_settings_trains_from_the_cli(tmp_path, monkeypatch):
    monkeypatch.setitem(
        registry.STRATEGIES, "hill", registry.Strategy("hill", "Hill", HillSettings, _hill)
    )
    out = tmp_path / "run"
    args = ["nominal", "--algorithm", "hill,pibb", "--hill-step", "0.2", "--hill-tries", "6",
            "--generations", "2", "--steps", "10", "--seeds", "1", "--eval-episodes", "1",
            "--quiet", "--backend", "mujoco", "--out", str(out)]  # fmt: skip
    assert run.main(args) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["algorithms"]["hill"]["settings"] == {"step": 0.2, "tries": 6}
    assert summary["algorithms"]["hill"]["env_steps_per_seed"] == 2 * 6 * 10
    cfg = json.loads((out / "config.json").read_text())
    hill = next(m for m in cfg["members"] if m["strategy"] == "hill")
    assert hill["settings"] == {"step": 0.2, "tries": 6}
    assert (
        run.main(["nominal", "--resume", "--quiet", "--out", str(out)]) == 0
    )  # config.json reads back
