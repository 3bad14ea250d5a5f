"""The sequential benchmark baseline computes the same controller as cpgjax."""

import sys
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from cpgjax import cpg, evaluate, rbfn

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
import reference_sequential as ref  # noqa: E402


def test_same_actions_for_same_params_and_signal():
    phi, alpha = cpg.PARAMETER_SETS["medium"]
    d = cpg.half_period_delay(phi, alpha)
    n_warm, t = 500, 120
    osc = ref.SequentialCPG(phi, alpha, d, 0.0, np.random.default_rng(0))
    for _ in range(n_warm):
        osc.step()
    ec = evaluate.EvalConfig()
    theta = np.asarray(evaluate.init_theta(jax.random.key(4), ec))
    net = ref.SequentialRBFN(*ref.unflatten(theta, learn_centres=True))
    seq = np.array([net(*osc.step()) for _ in range(t)])

    traj = cpg.trajectory(jnp.float32(phi), jnp.float32(alpha), n_warm + t)
    sig = cpg.Signal(traj[n_warm : n_warm + t], traj[n_warm - d : n_warm - d + t])
    ours = np.asarray(rbfn.actions(evaluate.unravel(ec, jnp.asarray(theta)), sig))
    # float32 round-off of 600 oscillator steps in NumPy vs XLA
    np.testing.assert_allclose(seq, ours, atol=2e-4)


def test_fixed_centre_unflatten_matches():
    ec = evaluate.EvalConfig(network=rbfn.RBFNConfig(learn_centres=False))
    theta = np.asarray(evaluate.init_theta(jax.random.key(1), ec))
    w, c = ref.unflatten(theta, learn_centres=False)
    p = evaluate.unravel(ec, jnp.asarray(theta))
    np.testing.assert_array_equal(w, np.asarray(p.weights))
    np.testing.assert_array_equal(c, np.asarray(rbfn.fixed_centres()))
