import os
import subprocess
import sys
import textwrap

import gymnasium as gym
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from cpgjax import halfcheetah as hc
from cpgjax import physics, rbfn
from cpgjax.physics import mujoco_c


def gym_return(actions, qpos, qvel):
    env = gym.make("HalfCheetah-v5")
    env.reset(seed=0)
    env.unwrapped.set_state(qpos, qvel)
    total = 0.0
    for a in actions:
        _, r, terminated, truncated, _ = env.step(a)
        assert not terminated
        total += r
    env.close()
    return total


def test_model_is_gymnasiums():
    m = hc.HALF_CHEETAH.model()
    assert abs(m.body_mass.sum() - 14.0) < 1e-9  # settotalmass still honoured
    assert (m.nq, m.nv, m.nu) == (9, 9, 6)
    np.testing.assert_array_equal(m.actuator_gear[:, 0], [120, 90, 60, 120, 60, 30])
    assert hc.HALF_CHEETAH.dt == pytest.approx(0.05)
    env = gym.make("HalfCheetah-v5")
    assert env.unwrapped.dt == pytest.approx(hc.HALF_CHEETAH.dt)
    assert env.unwrapped.frame_skip == hc.HALF_CHEETAH.frame_skip


def test_mujoco_backend_reproduces_gymnasium():
    rng = np.random.default_rng(0)
    n, t = 4, 120
    actions = rng.uniform(-1, 1, (n, t, 6))
    qpos, qvel = hc.reset_state(jax.random.split(jax.random.key(0), n))
    qpos, qvel = np.asarray(qpos, np.float64), np.asarray(qvel, np.float64)
    ours = np.asarray(hc.episode_return(jnp.asarray(actions), qpos, qvel, backend="mujoco"))
    # float32 at the JAX boundary: Gymnasium gets the same float32-rounded actions
    theirs = np.array(
        [gym_return(actions[i].astype(np.float32), qpos[i], qvel[i]) for i in range(n)]
    )
    np.testing.assert_allclose(ours, theirs, rtol=1e-6, atol=1e-5)


def test_reset_distribution_matches_gymnasium():
    qpos, qvel = map(np.asarray, hc.reset_state(jax.random.split(jax.random.key(1), 4000)))
    env = gym.make("HalfCheetah-v5")
    ref_q, ref_v = [], []
    for s in range(400):
        env.reset(seed=s)
        ref_q.append(env.unwrapped.data.qpos.copy())
        ref_v.append(env.unwrapped.data.qvel.copy())
    ref_q, ref_v = np.array(ref_q), np.array(ref_v)
    assert np.abs(qpos).max() <= 0.1 and np.abs(ref_q).max() <= 0.1
    np.testing.assert_allclose(qpos.std(), ref_q.std(), rtol=0.1)  # U(-0.1, 0.1): 0.0577
    np.testing.assert_allclose(qvel.std(), ref_v.std(), rtol=0.1)  # 0.1 N(0, 1)


@pytest.mark.slow
def test_backends_agree_in_float64():
    code = textwrap.dedent(
        """
        import jax
        jax.config.update("jax_enable_x64", True)
        import numpy as np, jax.numpy as jnp
        from cpgjax import cpg, rbfn, halfcheetah as hc
        # CPG-RBFN controllers, the case that matters (uniform random torques are chaotic
        # enough that round-off alone grows past 1e-3 within 100 steps)
        keys = jax.random.split(jax.random.key(3), 8)
        sig = cpg.batch_signal(keys, cpg.set_table(), jnp.arange(8) % 3, 100)
        a = jax.vmap(rbfn.actions)(jax.vmap(rbfn.init)(keys), sig)
        qp, qv = hc.reset_state(keys)
        c = hc.episode_return(a, qp, qv, backend="mujoco")
        m = jax.jit(lambda a, p, v: hc.episode_return(a, p, v, backend="mjx"))(a, qp, qv)
        assert c.dtype == jnp.float64 and m.dtype == jnp.float64
        print(repr(np.asarray(c).tolist()), repr(np.asarray(m).tolist()))
        """
    )
    env = dict(os.environ, JAX_PLATFORMS="cpu")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env)
    assert out.returncode == 0, out.stderr[-2000:]
    c, m = _parse_two_lists(out.stdout)
    np.testing.assert_allclose(m, c, atol=1e-3)


def _parse_two_lists(stdout):
    import ast

    line = stdout.strip().splitlines()[-1]
    i = line.index("] [") + 1
    return np.array(ast.literal_eval(line[:i])), np.array(ast.literal_eval(line[i + 1 :]))


@pytest.mark.slow
def test_backends_agree_on_average_in_float32():
    # In float32 MJX's returns differ from the C engine's (float64) by round-off carried
    # through chaotic gaits, not by a gap: the scale is the C engine against itself with
    # the start state nudged by float32's resolution (on CPU-2 an episode moves by up to
    # 1.9 that way, and the mean of 24 by 0.2).  MJX must stay on that scale, and its mean
    # must not be offset beyond three standard errors of its differences (a real gap, as
    # a wrong friction frame, shows as an offset; test_backends_agree_in_float64 holds
    # float64 to 1e-3).
    from cpgjax import cpg

    n, t = 24, 100
    keys = jax.random.split(jax.random.key(3), n)
    tab = cpg.set_table()
    sig = cpg.batch_signal(keys, tab, jnp.zeros(n, jnp.int32), t)
    cfg = rbfn.RBFNConfig(init_mean=0.0)  # mixed-sign weights give varied gaits
    params = jax.vmap(lambda k: rbfn.init(k, cfg))(keys)
    acts = jax.vmap(lambda p, s: rbfn.actions(p, s, cfg))(params, sig)
    qp, qv = hc.reset_state(keys)
    c = np.asarray(hc.episode_return(acts, qp, qv, backend="mujoco"), np.float64)
    nudged = qp * (1 + 1e-7) + 1e-7
    c_nudged = np.asarray(hc.episode_return(acts, nudged, qv, backend="mujoco"), np.float64)
    m = jax.jit(lambda *x: hc.episode_return(*x, backend="mjx"))(acts, qp, qv)
    d, roundoff = np.asarray(m, np.float64) - c, c_nudged - c
    assert np.all(np.isfinite(d))
    assert np.abs(d).mean() <= 3 * np.abs(roundoff).mean() + 0.05
    assert abs(d.mean()) <= 3 * d.std(ddof=1) / np.sqrt(n) + 1e-3


def test_callable_under_jit_vmap_scan_with_one_batched_call(monkeypatch):
    calls = []
    real = mujoco_c.Simulator.terms

    def spy(self, actions, qpos0, qvel0):
        calls.append(actions.shape[0])
        return real(self, actions, qpos0, qvel0)

    monkeypatch.setattr(mujoco_c.Simulator, "terms", spy)
    s, b, t = 3, 4, 20
    acts = jax.random.uniform(jax.random.key(0), (s, b, t, 6), minval=-1, maxval=1)
    qp, qv = hc.reset_state(jax.random.split(jax.random.key(1), s * b))
    qp, qv = qp.reshape(s, b, 9), qv.reshape(s, b, 9)
    f = jax.jit(jax.vmap(lambda a, p, v: hc.episode_return(a, p, v, backend="mujoco")))
    r = f(acts, qp, qv)
    assert calls == [s * b]  # the whole (seed x population) batch in one call
    single = np.stack(
        [np.asarray(hc.episode_return(acts[i], qp[i], qv[i], backend="mujoco")) for i in range(s)]
    )
    np.testing.assert_allclose(np.asarray(r), single, rtol=1e-6)

    def body(c, x):
        return c + hc.episode_return(*x, backend="mujoco").sum(), None

    total, _ = jax.jit(lambda xs: jax.lax.scan(body, 0.0, xs))((acts, qp, qv))
    assert np.isclose(float(total), float(np.asarray(r).sum()), rtol=1e-5)


@pytest.mark.parametrize(
    "acts,qp,qv,word",
    [
        ((2, 10, 5), (2, 9), (2, 9), "actions has shape [2, 10, 5]; expected [*, *, 6]"),
        ((2, 10, 6), (3, 9), (2, 9), "qpos0 has shape [3, 9]; expected [2, 9]"),
        ((2, 10, 6), (2, 9), (2, 8), "qvel0 has shape [2, 8]; expected [2, 9]"),
        ((10, 6), (2, 9), (2, 9), "actions has shape [10, 6]"),
    ],
)
def test_bad_shapes(acts, qp, qv, word):
    with pytest.raises(ValueError) as e:
        hc.episode_return(jnp.zeros(acts), jnp.zeros(qp), jnp.zeros(qv))
    assert word in str(e.value)


def test_non_finite_actions_and_unknown_backend():
    a = jnp.zeros((1, 5, 6)).at[0, 2, 1].set(jnp.nan)
    with pytest.raises(
        ValueError, match=r"actions has a non-finite entry nan at index \(0, 2, 1\)"
    ):
        hc.episode_return(a, jnp.zeros((1, 9)), jnp.zeros((1, 9)))
    with pytest.raises(
        ValueError, match="backend 'gpu' is not a concrete backend; allowed: mujoco"
    ):
        hc.episode_return(jnp.zeros((1, 5, 6)), jnp.zeros((1, 9)), jnp.zeros((1, 9)), backend="gpu")
    # the default, auto, is this host's choice (the C engine on a CPU), not an error
    x = jnp.full((1, 5, 6), 0.3), jnp.zeros((1, 9)), jnp.zeros((1, 9))
    want = hc.episode_return(*x, backend=physics.resolve("auto")[0])
    np.testing.assert_array_equal(np.asarray(hc.episode_return(*x)), np.asarray(want))


@pytest.mark.parametrize("backend", ["mujoco", pytest.param("mjx", marks=pytest.mark.slow)])
def test_diverged_simulation_returns_nan(backend):
    a = jnp.zeros((2, 5, 6))
    qv = jnp.zeros((2, 9)).at[0].set(1e30)  # the first blows up, the second is fine
    f = jax.jit(lambda a, p, v: hc.episode_return(a, p, v, backend=backend))
    r = np.asarray(f(a, jnp.zeros((2, 9)), qv))
    assert np.isnan(r[0]) and np.isfinite(r[1])
    # traced NaN actions come back as NaN too
    r = np.asarray(f(a.at[1, 0, 0].set(jnp.nan), jnp.zeros((2, 9)), jnp.zeros((2, 9))))
    assert np.isfinite(r[0]) and np.isnan(r[1])
