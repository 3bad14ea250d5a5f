import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from cpgjax import cpg


@pytest.mark.parametrize("name,period", [("nominal", 34), ("medium", 25), ("high", 20)])
def test_period_matches_table(name, period):
    phi, alpha = cpg.PARAMETER_SETS[name]
    assert cpg.period_steps(phi, alpha) == period
    assert cpg.half_period_delay(phi, alpha) == period // 2


@pytest.mark.parametrize("name", cpg.SET_NAMES)
def test_amplitude(name):
    phi, alpha = cpg.PARAMETER_SETS[name]
    traj = np.asarray(cpg.trajectory(jnp.float32(phi), jnp.float32(alpha), 3000))[1000:]
    assert abs(np.abs(traj).max() - 0.648) < 0.005


def test_update_is_eq1_by_hand():
    # a(1) = alpha R(phi) tanh(a(0)) worked out by hand for a(0) = (0.2, 0).
    phi, alpha = 0.06 * math.pi, 1.1
    t = math.tanh(0.2)
    expect = [alpha * math.cos(phi) * t, -alpha * math.sin(phi) * t]
    got = np.asarray(cpg.trajectory(jnp.float32(phi), jnp.float32(alpha), 1))[0]
    np.testing.assert_allclose(got, expect, rtol=1e-6)


def test_signal_is_the_oscillator_after_a_random_warmup():
    tab = cpg.set_table()
    s = cpg.set_signal(jax.random.key(3), tab, 0, 200)
    w = np.asarray(cpg.weight_matrix(tab.phi[0], tab.alpha[0]))
    cur = np.asarray(s.current)
    np.testing.assert_allclose(cur[1:], np.tanh(cur[:-1]) @ w.T, atol=1e-6)
    # the delayed signal is the same oscillator 17 steps earlier
    np.testing.assert_allclose(np.asarray(s.delayed)[17:], cur[:-17], atol=1e-6)
    starts = [np.asarray(cpg.set_signal(jax.random.key(k), tab, 0, 5).current[0]) for k in range(8)]
    assert len({tuple(np.round(x, 5)) for x in starts}) == 8  # random phases


def test_noise_statistics_and_no_feedback():
    tab = cpg.set_table()
    key = jax.random.key(7)
    clean = cpg.set_signal(key, tab, 1, 4000, 0.0)
    noisy = cpg.set_signal(key, tab, 1, 4000, 0.05)
    diff = np.asarray(noisy.current - clean.current)
    assert abs(diff.mean()) < 0.003
    assert abs(diff.std() - 0.05) < 0.002
    # the noiseless trajectory underneath is unchanged: still the exact oscillator recursion
    w = np.asarray(cpg.weight_matrix(tab.phi[1], tab.alpha[1]))
    under = np.asarray(noisy.current) - diff
    np.testing.assert_allclose(under[1:], np.tanh(under[:-1]) @ w.T, atol=1e-5)
    # noise on the delayed signal is the noise that sample had when it was current
    d = np.asarray(noisy.delayed)[12:] - np.asarray(clean.delayed)[12:]
    np.testing.assert_allclose(d, diff[:-12], atol=1e-6)


def test_batch_signal_deterministic_and_jittable():
    tab = cpg.set_table()
    keys = jax.random.split(jax.random.key(0), 6)
    idx = jnp.array([0, 1, 2, 0, 1, 2])
    f = jax.jit(lambda k, i: cpg.batch_signal(k, tab, i, 50, 0.05))
    a, b = f(keys, idx), f(keys, idx)
    assert a.current.shape == (6, 50, 2) and a.delayed.shape == (6, 50, 2)
    np.testing.assert_array_equal(np.asarray(a.current), np.asarray(b.current))


@pytest.mark.parametrize(
    "kwargs,word",
    [
        (dict(phi=4.0, alpha=1.1), "phi=4.0"),
        (dict(phi=-math.pi, alpha=1.1), "phi="),
        (dict(phi=0.2, alpha=0.0), "alpha=0.0"),
        (dict(phi=0.2, alpha=1.1, noise_sigma=-0.1), "noise sigma=-0.1"),
    ],
)
def test_bad_settings_raise(kwargs, word):
    with pytest.raises(ValueError, match="allowed") as e:
        cpg.validate(**kwargs)
    assert word in str(e.value)


def test_unknown_set_name():
    with pytest.raises(ValueError, match="allowed: nominal, medium, high"):
        cpg.set_table(("nominal", "fast"))


def test_signal_noise_is_not_fed_back_and_state_noise_is():
    from cpgjax.cpg import _episode, step, trajectory, weight_matrix

    phi, alpha = cpg.PARAMETER_SETS["nominal"]
    phi, alpha = jnp.float32(phi), jnp.float32(alpha)
    traj = trajectory(phi, alpha, cpg.WARMUP_MAX + 50)
    w = weight_matrix(phi, alpha)
    key = jax.random.key(3)
    clean = _episode(key, traj, w, 17, 50, 0.0, 17, "signal")
    sig = _episode(key, traj, w, 17, 50, 0.05, 17, "signal")
    state = _episode(key, traj, w, 17, 50, 0.05, 17, "state")
    # without noise both placements are the noiseless oscillator
    np.testing.assert_allclose(_episode(key, traj, w, 17, 50, 0.0, 17, "state").current,
                               clean.current, atol=1e-6)  # fmt: skip
    # signal noise: the oscillator underneath is untouched, each sample is off by its noise
    noise = np.asarray(sig.current - clean.current)
    assert 0.03 < noise.std() < 0.07
    np.testing.assert_allclose(np.asarray(step(clean.current[9], w)), clean.current[10], atol=1e-6)
    # state noise: the next update reads the noisy activation, so the phase drifts
    drift = np.asarray(state.current - clean.current)
    assert np.abs(drift[-10:]).mean() > np.abs(noise[-10:]).mean()
    nxt = np.asarray(step(state.current[9], w))
    n10 = np.asarray(state.current[10]) - nxt  # what remains is that step's noise draw alone
    assert 0 < np.abs(n10).max() < 0.25


def test_fixed_start_phase_is_the_a1_maximum():
    table = cpg.set_table()
    keys = jax.random.split(jax.random.key(0), 6)
    idx = jnp.array([0, 0, 1, 1, 2, 2])
    fixed = cpg.batch_signal(keys, table, idx, 60, 0.0, "signal", jnp.ones(6, bool)).current
    rand = cpg.batch_signal(keys, table, idx, 60).current
    for i in range(6):
        a1 = np.asarray(fixed[i, :, 0])
        period = cpg.period_steps(*cpg.PARAMETER_SETS[cpg.SET_NAMES[int(idx[i])]])
        assert a1[0] == pytest.approx(a1[:period].max(), abs=1e-6)  # starts at the maximum
    np.testing.assert_array_equal(fixed[0], fixed[1])  # the same start whatever the key
    assert not np.array_equal(rand[0], rand[1])  # random phases differ
