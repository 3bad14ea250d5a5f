import jax
import jax.numpy as jnp
import numpy as np
import pytest
from jax.extend.random import threefry_2x32

from cpgjax import lowering

# Random123's known-answer vectors of threefry2x32 with 20 rounds: (key, counter) -> output
KAT = [
    ((0x00000000, 0x00000000), (0x00000000, 0x00000000), (0x6B200159, 0x99BA4EFE)),
    ((0xFFFFFFFF, 0xFFFFFFFF), (0xFFFFFFFF, 0xFFFFFFFF), (0x1CB996FC, 0xBB002BE7)),
    ((0x13198A2E, 0x03707344), (0x243F6A88, 0x85A308D3), (0xC4923A9C, 0x483DF7A0)),
]


@pytest.mark.parametrize("key, counter, expect", KAT)
def test_unrolled_threefry_gives_the_known_answers(key, counter, expect):
    assert lowering.UNROLLED  # the tested JAX has the rule
    out = jax.jit(threefry_2x32)(jnp.array(key, jnp.uint32), jnp.array(counter, jnp.uint32))
    np.testing.assert_array_equal(np.asarray(out), np.array(expect, np.uint32))


def test_random_bits_compile_without_a_loop_and_equal_the_rolled_hash():
    from jax._src.random import threefry2x32 as impl

    def bits(k):
        return jax.random.bits(jax.random.key(k), (1000,))

    text = jax.jit(bits).lower(7).as_text()
    assert "stablehlo.while" not in text  # unrolled on the CPU
    k1, k2 = jnp.uint32(0), jnp.uint32(7)
    x = jnp.arange(1000, dtype=jnp.uint32)
    rolled = impl._threefry2x32_lowering(k1, k2, x, x ^ jnp.uint32(0xDEADBEEF), True)
    unrolled = jax.jit(threefry_2x32)(jnp.stack([k1, k2]),
                                      jnp.concatenate([x, x ^ jnp.uint32(0xDEADBEEF)]))  # fmt: skip
    np.testing.assert_array_equal(np.concatenate([np.asarray(r) for r in rolled]), unrolled)


def test_loop_emitters_keep_an_evaluation_bit_for_bit():
    import os

    from cpgjax import evaluate, experiments

    assert lowering.LOOP and lowering.LOOP_EMITTERS in os.environ["XLA_FLAGS"]
    ec = experiments.config("alternating_noisy", "ea", steps=25, backend="mujoco").eval_config
    theta = jax.random.normal(jax.random.key(3), (4, evaluate.dim(ec)))
    sets = jnp.array([0, 1, 2, 0])

    def ret(t, k, s):
        return evaluate.rollout(ec, t, k, s, noise_sigma=jnp.float32(0.05)).ret

    fusion = {"xla_cpu_use_fusion_emitters": True}  # XLA's default, for this program only
    theirs = jax.jit(ret, compiler_options=fusion)(theta, jax.random.key(1), sets)
    ours = jax.jit(ret)(theta, jax.random.key(1), sets)
    np.testing.assert_array_equal(np.asarray(theirs), np.asarray(ours))


BATCHED_EIGH = """
import cpgjax.lowering, jax, jax.numpy as jnp
@jax.jit
def f(a, b):  # two batched LAPACK calls that can run at once (two CMA-ES members' updates)
    return sum(x.sum() for x in (*jnp.linalg.eigh(a), *jnp.linalg.eigh(b)))
x = jax.random.normal(jax.random.key(0), (2, 10, 120, 120))
a, b = x @ x.transpose(0, 1, 3, 2)
for i in range(200):
    f(a + i, b - i).block_until_ready()
print(cpgjax.lowering.POOL)
"""


def test_batched_lapack_calls_at_once_finish_on_a_small_pool():
    """Two batched ``eigh`` in one program: on a pool of as many threads as the calls (a
    2-core CPU) both wait on their own batches and the process hangs; with the spare
    threads they finish."""
    import os
    import subprocess
    import sys

    env = {k: v for k, v in os.environ.items() if k != "NPROC"}
    out = subprocess.run([sys.executable, "-c", BATCHED_EIGH], env=env, capture_output=True,
                         text=True, timeout=300, check=True)  # fmt: skip
    cores = len(os.sched_getaffinity(0))
    assert int(out.stdout.split()[-1]) == cores + lowering.SPARE_THREADS
