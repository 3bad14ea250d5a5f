"""Ant and Walker2d (and Half Cheetah) against Gymnasium's own ``env.step``."""

import gymnasium as gym
import jax
import numpy as np
import pytest

from cpgjax import experiments, morphologies, physics, trainer

T = 60


def episodes(morph, n=3):
    """Smooth open-loop actions and Gymnasium reset states; Ant's first jumps out of range."""
    nu = morph.sizes[2]
    t = np.arange(T)[:, None]
    acts = np.stack(
        [
            np.tanh(2 * np.sin(0.3 * t * (1 + 0.3 * i) + np.arange(nu))) * (0.5 + 0.2 * i)
            for i in range(n)
        ]
    ).astype(np.float32)
    qp, qv = jax.vmap(lambda k: physics.reset_state(k, morph))(
        jax.random.split(jax.random.key(1), n)
    )
    qp, qv = np.array(qp, np.float64), np.array(qv, np.float64)
    if morph.name == "ant":
        qv[0, 2] = 4.0  # upwards: leaves the healthy z range within a few steps
    return acts, qp, qv


def gymnasium_return(morph, acts, qpos0, qvel0):
    env = gym.make(morph.gym_id).unwrapped
    env.reset(seed=0)
    env.set_state(qpos0, qvel0)
    total, steps = 0.0, 0
    for a in acts.astype(np.float64):
        _, r, terminated, _, _ = env.step(a)
        total, steps = total + r, steps + 1
        if terminated:
            break
    env.close()
    return total, steps


@pytest.fixture(scope="module", params=list(morphologies.MORPHOLOGIES))
def reference(request):
    morph = morphologies.get(request.param)
    acts, qp, qv = episodes(morph)
    gym_out = [gymnasium_return(morph, *x) for x in zip(acts, qp, qv, strict=True)]
    return (
        morph,
        (acts, qp, qv),
        np.array([g for g, _ in gym_out]),
        np.array([k for _, k in gym_out]),
    )


def test_c_engine_equals_gymnasium(reference):
    morph, (acts, qp, qv), gym_ret, gym_steps = reference
    ret, terms = physics.episode_outcome(acts, qp, qv, morph=morph, backend="mujoco")
    np.testing.assert_allclose(np.asarray(ret), gym_ret, rtol=1e-6, atol=1e-6)
    np.testing.assert_array_equal(np.asarray(terms.steps), gym_steps)
    if morph.terminate_when_unhealthy:  # an episode that ends early, as Gymnasium's does
        assert np.any(gym_steps < T)
        np.testing.assert_array_equal(np.asarray(terms.healthy), gym_steps - (gym_steps < T))
    else:
        assert np.all(gym_steps == T)
    if morph.contact_cost_weight:  # the contact term is really exercised
        assert float(np.max(terms.contact)) > 0


@pytest.mark.parametrize("backend", ["mjx", "warp"])
def test_gpu_engines_equal_gymnasium_in_float32(reference, backend):
    morph, (acts, qp, qv), gym_ret, gym_steps = reference
    if morph.name == "half_cheetah":
        pytest.skip(
            "Half Cheetah's GPU engines are checked in test_warp.py and test_halfcheetah.py"
        )
    if backend == "warp":
        pytest.importorskip("warp")
    if morph.name == "ant":
        pytest.xfail(
            "MJX and MJWarp agree with each other but not with the C engine once Ant's legs "
            "touch the floor (docs/morphologies.md)"
        )
    ret, terms = physics.episode_outcome(acts, qp, qv, morph=morph, backend=backend)
    np.testing.assert_allclose(np.asarray(ret), gym_ret, rtol=2e-5, atol=1e-4)
    np.testing.assert_array_equal(np.asarray(terms.steps), gym_steps)


def test_morphology_experiments_train_and_record_their_body():
    # a quadruped with 8 outputs and the trot's delayed pairs, trained a little
    cfg = trainer.TrainConfig("ant_nominal", "ea", generations=2, steps=20, backend="mujoco")
    ec = cfg.eval_config
    assert (ec.morph.name, ec.network.n_outputs, ec.network.delayed_outputs) == (
        "ant",
        8,
        (0, 1, 4, 5),
    )
    state, metrics = trainer.make_train(cfg).train([0])
    assert np.all(np.isfinite(np.asarray(metrics.best)))
    assert experiments.PAPER == ("nominal_fixed", "nominal", "alternating", "alternating_noisy")
    # --morphology puts any experiment on another body
    walker = trainer.TrainConfig("alternating", "ea", steps=20, morphology="walker2d").eval_config
    assert walker.morph is morphologies.WALKER2D and walker.cpg_sets == (
        "nominal",
        "medium",
        "high",
    )
    with pytest.raises(ValueError, match="unknown morphology 'dog'; allowed: half_cheetah, ant"):
        trainer.TrainConfig("nominal", "ea", morphology="dog")
