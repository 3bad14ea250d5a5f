"""Ant and Walker2d (and Half Cheetah) against Gymnasium's own ``env.step``."""

import gymnasium as gym
import jax
import mujoco
import numpy as np
import pytest

from cpgjax import experiments, morphologies, physics, rbfn, run, trainer
from cpgjax.physics import mujoco_c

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


def test_c_engine_stops_an_ended_episode_after_computing_it_exactly():
    # Walker2d's episodes are rolled out STRIDE env steps at a time until they end; every
    # step up to there equals one uninterrupted rollout, bit for bit
    morph, t = morphologies.WALKER2D, 2 * mujoco_c.STRIDE + 30
    sim, fs = mujoco_c.Simulator(morph, nthread=2), morph.frame_skip
    m = sim.model
    rng = np.random.default_rng(1)
    acts = rng.uniform(-1, 1, (6, t, m.nu)) * np.array([1, 0.5, 0.3, 0.2, 0, 0])[:, None, None]
    qv = rng.normal(0, 0.005, (6, m.nv))
    qv[5, 0] = 1e11  # MuJoCo resets it at once; the rollout repeats that state to its end
    init = sim.initial_states(np.tile(m.qpos0, (6, 1)), qv)
    ctrl = np.repeat(acts, fs, axis=1)
    whole = np.empty((6, t * fs, sim.nstate))
    sim.pool.rollout(m, sim.datas, init, ctrl, state=whole)
    until = np.full_like(whole, np.nan)
    with sim._lock:
        sim._until_ended(ctrl, init, until)
    terms = sim._chunk_terms(acts, init, whole)
    np.testing.assert_array_equal(sim._chunk_terms(acts, init, until), terms)
    steps = terms[2].astype(int)
    ended = steps[:5]  # in the first call, in a later one, never
    assert min(ended) < mujoco_c.STRIDE and any((mujoco_c.STRIDE < ended) & (ended < t))
    assert steps[4] == t, steps
    assert np.isnan(terms[0, 5])
    calls = np.minimum(-(-steps // mujoco_c.STRIDE) * mujoco_c.STRIDE, t)
    for i, k in enumerate(calls):
        np.testing.assert_array_equal(until[i, : k * fs], whole[i, : k * fs])
        assert np.all(np.isnan(until[i, k * fs :]))  # not simulated past the call it ended in


def test_c_engine_terms_do_not_depend_on_threads_or_order():
    # Ant's contact and x are replayed per episode on the worker threads
    morph = morphologies.ANT
    acts, qp, qv = (np.concatenate([x, x[::-1]]).astype(np.float64) for x in episodes(morph))
    one = mujoco_c.Simulator(morph, nthread=1).terms(acts, qp, qv)
    three = mujoco_c.Simulator(morph, nthread=3).terms(acts[::-1], qp[::-1], qv[::-1])
    np.testing.assert_array_equal(three[:, ::-1], one)
    assert np.any(one[4] > 0) and np.any(one[2] < T)  # contact replayed; an episode ended


@pytest.mark.parametrize("backend", ["mjx", "warp"])
@pytest.mark.slow
def test_gpu_engines_equal_gymnasium_in_float32(reference, backend):
    morph, (acts, qp, qv), gym_ret, gym_steps = reference
    if morph.name == "half_cheetah":
        pytest.skip(
            "Half Cheetah's GPU engines are checked in test_warp.py and test_halfcheetah.py"
        )
    if backend == "warp":
        pytest.importorskip("warp")
    if physics.gpu_engine_gaps(morph.model(), backend):  # refused: test_gpu_engines_on_ant
        pytest.skip(f"{backend} refuses {morph.name} (docs/morphologies.md)")
    ret, terms = physics.episode_outcome(acts, qp, qv, morph=morph, backend=backend)
    # Ant's second episode amplifies round-off: the C engine itself moves by up to 23 %
    # when its start state is nudged by float32's resolution; the others follow to 2e-5
    chaos = np.max([np.abs(np.asarray(physics.episode_outcome(
        acts, qp * (1 + e), qv, morph=morph, backend="mujoco")[0]) - gym_ret)
        for e in (1e-7, -1e-7)], axis=0)  # fmt: skip
    np.testing.assert_array_less(np.abs(np.asarray(ret) - gym_ret),
                                 2e-5 * np.abs(gym_ret) + 1e-4 + 2 * chaos)  # fmt: skip
    assert np.sum(chaos < 1e-4 * np.maximum(1, np.abs(gym_ret))) >= 2  # most are not chaotic
    np.testing.assert_array_equal(np.asarray(terms.steps), gym_steps)


def test_gpu_engines_on_ant():
    # mujoco-mjx 4.1 integrates RK4 with MuJoCo C's Munthe-Kaas correction in both engines,
    # and MJWarp orients a capsule's friction pyramid as MuJoCo C does; MJX does not yet:
    # it refuses Ant in one line, before any compilation
    morph = morphologies.ANT
    acts, qp, qv = np.zeros((1, 2, 8), np.float32), *physics.reset_state(jax.random.key(0), morph)
    with pytest.raises(ValueError) as e:
        physics.episode_outcome(acts, qp[None], qv[None], morph=morph, backend="mjx")
    msg = str(e.value)
    assert "\n" not in msg and msg.startswith("backend 'mjx' cannot simulate ant")
    assert "pyramidal friction cones on 12 capsule-plane pair(s)" in msg
    assert "RK4" not in msg
    assert msg.endswith("use backend 'mujoco' (docs/morphologies.md)")
    assert physics.gpu_engine_gaps(morph.model(), "warp") == []
    old = [g.split(" (")[0] for g in physics.gpu_engine_gaps(morph.model(), "warp", (3, 17))]
    assert old == ["RK4 on the free joint 'root'",
                   "pyramidal friction cones on 12 capsule-plane pair(s) such as 'floor'/'aux_1_geom'"]  # noqa: E501  # fmt: skip


def _capsule_over_plane(joints="<freejoint/>", fromto="0 0 0 0.2 0.2 -0.5", opt='integrator="RK4"'):
    return mujoco.MjModel.from_xml_string(
        f'<mujoco><option {opt}/><worldbody><geom type="plane" size="5 5 1"/>'
        f'<body pos="0 0 1">{joints}<geom type="capsule" size="0.08" fromto="{fromto}"/>'
        "</body></worldbody></mujoco>"
    )


def test_gpu_engine_gaps_name_only_what_differs():
    def gaps(*args, release=(3, 17), **kwargs):  # both gaps, as mujoco-mjx 3.17 had them
        m = _capsule_over_plane(*args, **kwargs)
        return [g.split(" (")[0] for g in physics.gpu_engine_gaps(m, "mjx", release)]

    rk4 = "RK4 on the free joint '#0'"
    cones = "pyramidal friction cones on 1 capsule-plane pair(s) such as '#0'/'#1'"
    assert gaps() == [rk4, cones]
    assert gaps(opt='integrator="Euler"') == [cones]
    assert gaps(opt='integrator="RK4" cone="elliptic"') == [rk4]  # a round cone: any frame
    along_x = "0 0 0 0.2 0 -0.5"
    assert gaps('<joint type="hinge" axis="0 0 1"/>', along_x) == [cones]  # it can turn
    # kept in the x-z plane the pyramid is the same in either frame (Walker2d, Half Cheetah)
    planar = '<joint type="slide" axis="1 0 0"/><joint type="hinge" axis="0 1 0"/>'
    assert gaps(planar, along_x) == []
    assert gaps(planar) == [cones]  # leaning out of it
    assert gaps(release=(4, 1)) == [cones]  # RK4 as MuJoCo C from mujoco-mjx 4.1
    for morph in (morphologies.HALF_CHEETAH, morphologies.WALKER2D):
        assert physics.gpu_engine_gaps(morph.model(), "warp") == []


def test_morphology_experiments_train_and_record_their_body():
    # a quadruped with 8 outputs and the trot's delayed pairs, trained a little
    cfg = experiments.config("ant_nominal", "ea", generations=2, steps=20, backend="mujoco")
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
    walker = experiments.config("alternating", "ea", steps=20, body="walker2d").eval_config
    assert walker.morph is morphologies.WALKER2D and walker.cpg_sets == (
        "nominal",
        "medium",
        "high",
    )
    with pytest.raises(ValueError, match="body='dog' is unknown; allowed: half_cheetah, ant"):
        experiments.config("nominal", "ea", body="dog")


def test_a_body_brings_its_network_settings_unless_they_are_given():
    # Walker2d falls from the paper's N(-1, 1) weights: on it any experiment draws N(0, 0.1^2)
    paper, small = rbfn.Network(), rbfn.Network(weight_std=0.1)
    assert experiments.config("alternating", body="walker2d").network == small
    assert experiments.config("walker2d_nominal").network == small
    assert experiments.config("walker2d_nominal", body="half_cheetah").network == paper
    assert experiments.config("alternating", body="ant").network == paper

    def member(*flags):
        args = run.build_parser().parse_args(["alternating", "--algorithm", "ea", *flags])
        return run._config(args)[0].members[0]

    assert member("--body", "walker2d").network == small
    assert member("--body", "walker2d", "--network-weight-std", "0.3").network.weight_std == 0.3
    assert member().network == paper and member().body == "half_cheetah"
