"""Each reading of the authors' code (SPEC section 8) as a switch, on hand-worked cases.

Every switch's default is cpgjax's behaviour; the non-default values are the authors'
``evolutionary/`` and ``controller/`` code.  No physics here: fitness is a fake.
"""

import dataclasses
import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from cpgjax import cpg, evaluate, rbfn, trainer
from cpgjax.algorithms import Algorithm, Ask, ea, pibb

T = 30  # episode length of these tests


def _ec(**kw):
    base = dict(steps=T, cpg_sets=cpg.SET_NAMES, noise_sigma=0.05)
    return evaluate.EvalConfig(**{**base, **kw})


# --- selection -------------------------------------------------------------------------


@pytest.mark.parametrize(
    "f,u,expect",
    [
        # p = [.1, .2, .7], cumulative [.1, .3, 1]: the first cumulative sum above u
        ([1.0, 2.0, 7.0], [0.05, 0.15, 0.29, 0.31, 0.99], [0, 1, 1, 2, 2]),
        # all negative: p = f / sum f is the same, so the worst (-7) is likeliest
        ([-1.0, -2.0, -7.0], [0.05, 0.15, 0.29, 0.31, 0.99], [0, 1, 1, 2, 2]),
        # mixed signs, p = [.75, -.25, .5], cumulative [.75, .5, 1]: index 1 never
        ([3.0, -1.0, 2.0], [0.1, 0.74, 0.76, 0.99], [0, 0, 2, 2]),
        # sum -1, p = [3, -1, -1], cumulative [3, 2, 1]: always index 0
        ([-3.0, 1.0, 1.0], [0.0, 0.5, 0.99], [0, 0, 0]),
        # NaN left out: p = [0, .25, .75] over the finite ones, cumulative [0, .25, 1]
        ([float("nan"), 1.0, 3.0], [0.0, 0.1, 0.3, 0.99], [1, 1, 2, 2]),
        # finite sum 0: p = [-inf, inf], cumulative [-inf, nan]: no hit, the first finite
        ([float("nan"), -1.0, 1.0], [0.5], [1]),
        ([float("nan")] * 3, [0.5], [0]),  # nothing finite: index 0
    ],
)
def test_proportional_roulette_hand_worked(f, u, expect):
    got = ea.proportional_index(jnp.array(f), jnp.array(u))
    np.testing.assert_array_equal(np.asarray(got), expect)


def test_proportional_roulette_frequencies_and_default_rule():
    f = jnp.array([1.0, 2.0, 7.0])
    idx = np.asarray(ea.roulette_select(jax.random.key(0), f, 20_000, "proportional"))
    np.testing.assert_allclose(np.bincount(idx, minlength=3) / 20_000, [0.1, 0.2, 0.7], atol=0.02)
    key = jax.random.key(1)
    np.testing.assert_array_equal(  # the default rule is the shifted one, unchanged
        ea.roulette_select(key, f, 50),
        jax.random.choice(key, 3, (50,), p=ea.roulette_probabilities(f)),
    )


# --- mutation --------------------------------------------------------------------------


def test_mutation_with_replacement_hand_worked():
    parents = jnp.arange(12.0).reshape(3, 4)
    key, m, sigma = jax.random.key(4), 6, 0.5  # 6 draws over 4 entries: repeats for sure
    got = np.asarray(ea.mutate(key, parents, m, sigma, "replacement"))
    k_pick, k_noise = jax.random.split(key)
    idx = np.asarray(jax.random.randint(k_pick, (3, m), 0, 4))
    noise = np.asarray(sigma * jax.random.normal(k_noise, (3, m)))
    expect = np.asarray(parents).copy()
    for r in range(3):
        for j in range(m):  # the authors' loop: each draw adds its own sample
            expect[r, idx[r, j]] += noise[r, j]
    np.testing.assert_allclose(got, expect, rtol=0, atol=1e-6)
    for r in range(3):
        assert len(set(idx[r])) < m  # a repeated index got two (or more) samples
        np.testing.assert_allclose((got - parents)[r].sum(), noise[r].sum(), atol=1e-5)


def test_mutation_default_is_distinct():
    parents = jnp.zeros((20, 160))
    key = jax.random.key(0)
    np.testing.assert_array_equal(
        ea.mutate(key, parents, 16, 0.01), ea.mutate(key, parents, 16, 0.01, "distinct")
    )
    assert np.all((np.asarray(ea.mutate(key, parents, 16, 0.01)) != 0).sum(axis=1) == 16)
    rep = np.asarray(ea.mutate(key, parents, 16, 0.01, "replacement"))
    assert np.all((rep != 0).sum(axis=1) <= 16)


# --- initial clamp ---------------------------------------------------------------------


def test_initial_clamp_off_leaves_out_of_range_centres():
    cfg = rbfn.RBFNConfig()
    key = jax.random.key(2)
    raw = rbfn.init(key, cfg, clamp=False)
    kw, kc = jax.random.split(key)
    np.testing.assert_array_equal(raw.centres, -1.0 + jax.random.normal(kc, (20, 2)))
    b = rbfn.centre_bound()
    assert np.abs(np.asarray(raw.centres)).max() > b  # N(-1, 1): most lie below -0.648
    clamped = rbfn.init(key, cfg)
    np.testing.assert_array_equal(clamped.centres, jnp.clip(raw.centres, -b, b))
    np.testing.assert_array_equal(clamped.weights, raw.weights)
    ec = _ec()
    np.testing.assert_array_equal(evaluate.init_theta(key, ec), evaluate.ravel(clamped))
    np.testing.assert_array_equal(evaluate.init_theta(key, ec, clamp=False), evaluate.ravel(raw))
    # children are always projected: an unclamped initial individual's child is in range
    child = evaluate.project(ec, evaluate.init_theta(key, ec, clamp=False)[None])
    assert np.abs(np.asarray(evaluate.unravel(ec, child[0]).centres)).max() <= b + 1e-6


# --- noise start -----------------------------------------------------------------------


@functools.partial(jax.jit, static_argnames=("noise", "noise_start", "fixed"))
def _one(key, noise, sigma, noise_start="window", fixed=False, history=None):
    tab = cpg.set_table(("nominal",))
    return cpg.set_signal(key, tab, 0, T, sigma, noise, fixed, noise_start, history)


def test_noise_start_episode_keeps_the_fixed_phase_under_state_noise():
    key, sigma, h = jax.random.key(5), 0.05, 17
    clean = _one(key, "signal", 0.0, fixed=True)
    a1 = np.asarray(clean.current[:34, 0])
    assert a1[0] == pytest.approx(a1.max(), abs=1e-6)  # the noiseless start: the a1 maximum
    _, k_noise = jax.random.split(key)
    draws = np.asarray(jax.random.normal(k_noise, (T + h, 2)))
    ep = _one(key, "state", sigma, "episode", fixed=True)
    # the first sample is the a1 maximum plus that step's noise only
    np.testing.assert_allclose(ep.current[0], clean.current[0] + sigma * draws[h], atol=1e-6)
    # and the samples before the episode are the noiseless oscillator
    np.testing.assert_allclose(ep.delayed[:h], clean.delayed[:h], atol=1e-6)
    # "window": the noisy oscillator ran 17 steps before the episode, the phase scatters
    win = _one(key, "state", sigma, "window", fixed=True)
    assert np.abs(np.asarray(win.current[0] - clean.current[0]) - sigma * draws[h]).max() > 1e-3
    # over many episodes the start spreads by one step's noise only under "episode"
    keys = jax.random.split(jax.random.key(6), 200)
    tab = cpg.set_table(("nominal",))
    idx, fixed = jnp.zeros(200, jnp.int32), jnp.ones(200, bool)
    first = {
        ns: np.asarray(cpg.batch_signal(keys, tab, idx, 5, sigma, "state", fixed, ns).current[:, 0])
        for ns in cpg.NOISE_STARTS
    }
    spread = {ns: np.std(x, axis=0) for ns, x in first.items()}  # per coordinate
    np.testing.assert_allclose(spread["episode"], sigma, rtol=0.2)
    assert spread["window"].max() > 2 * spread["episode"].max()


def test_noise_start_episode_under_signal_noise_keeps_the_pre_episode_noiseless():
    key, sigma, h = jax.random.key(7), 0.05, 17
    clean = _one(key, "signal", 0.0)
    win = _one(key, "signal", sigma)
    ep = _one(key, "signal", sigma, "episode")
    close = functools.partial(np.testing.assert_allclose, rtol=0, atol=1e-6)  # (jit's FMA)
    close(ep.current, win.current)  # the same episode noise
    close(ep.delayed[:h], clean.delayed[:h])  # noiseless before the episode
    close(ep.delayed[h:], win.delayed[h:])
    assert not np.allclose(win.delayed[:h], clean.delayed[:h])  # "window": noisy before


def test_noise_start_default_is_today_formula():
    # the default cuts the noisy window out of the noiseless trajectory exactly as before
    tab = cpg.set_table(("nominal",))
    key, sigma, h = jax.random.key(8), 0.05, 17
    got = _one(key, "signal", sigma)
    k_warm, k_noise = jax.random.split(key)
    n_warm = int(jax.random.randint(k_warm, (), cpg.WARMUP_MIN, cpg.WARMUP_MAX + 1))
    traj = cpg.trajectory(tab.phi[0], tab.alpha[0], cpg.WARMUP_MAX + T)
    window = traj[n_warm - h : n_warm + T] + sigma * jax.random.normal(k_noise, (T + h, 2))
    np.testing.assert_allclose(got.current, window[h:], rtol=0, atol=1e-6)
    np.testing.assert_allclose(got.delayed, window[:T], rtol=0, atol=1e-6)


# --- delay line ------------------------------------------------------------------------


def test_carried_delay_line_hand_worked():
    h = 17
    hist = jnp.arange(2.0 * h).reshape(h, 2)  # most recent last
    s = _one(jax.random.key(9), "signal", 0.05, history=hist)
    plain = _one(jax.random.key(9), "signal", 0.05)
    np.testing.assert_array_equal(s.current, plain.current)  # the episode itself is the same
    np.testing.assert_array_equal(s.delayed[:h], hist)  # delay 17 = H: the whole line
    np.testing.assert_array_equal(s.delayed[h:], s.current[:-h])
    # a shorter delay (medium: 12) reads the line's last 12 values first
    tab = cpg.set_table(cpg.SET_NAMES)
    m = cpg.set_signal(jax.random.key(9), tab, 1, T, 0.0, history=hist)
    np.testing.assert_array_equal(m.delayed[:12], hist[h - 12 :])
    np.testing.assert_array_equal(m.delayed[12:], m.current[:-12])
    with pytest.raises(ValueError, match="allowed"):
        _one(jax.random.key(9), "signal", 0.0, history=jnp.zeros((3, 2)))


def test_carried_delay_line_new_reads_zeros_and_survivor_its_last_episode():
    ec = _ec(delay_line="carried", noise_placement="state", start_phase="fixed")
    h = evaluate.history_length(ec)
    assert h == 17
    n, sets = 3, jnp.array([0, 1, 2])
    delays = cpg.set_table(cpg.SET_NAMES).delay
    signals = jax.jit(lambda k, f, h: evaluate.signals(ec, k, n, sets, f, h)[0])
    q1 = Ask(jnp.zeros((n, 160)), jax.random.key(10), None, sets, jnp.ones(n, bool))
    sig1 = signals(q1.key, q1.fresh, None)
    for i, d in enumerate(delays):  # a new individual's delayed kernels read 0 at first
        np.testing.assert_array_equal(sig1.delayed[i, :d], 0.0)
        np.testing.assert_array_equal(sig1.delayed[i, d:], sig1.current[i, :-d])
    tail = jax.jit(functools.partial(evaluate.signal_tail, ec))(q1)
    np.testing.assert_array_equal(tail, sig1.current[:, T - h :])  # the last H values
    q2 = q1._replace(key=jax.random.key(11), fresh=jnp.zeros(n, bool), history=tail)
    sig2 = signals(q2.key, q2.fresh, q2.history)
    for i, d in enumerate(delays):  # a survivor reads the last values of its last episode
        np.testing.assert_array_equal(sig2.delayed[i, :d], sig1.current[i, T - d :])
        np.testing.assert_array_equal(sig2.delayed[i, d:], sig2.current[i, :-d])
    # the actions are those of the carried signal
    theta = jax.vmap(lambda k: evaluate.init_theta(k, ec))(jax.random.split(q2.key, n))
    acts = jax.jit(lambda t: evaluate.episodes(ec, t, q2.key, sets, q2.fresh, tail).actions)
    params = jax.vmap(lambda t: evaluate.unravel(ec, t))(theta)
    by_hand = jax.vmap(lambda p, s: rbfn.actions(p, s, ec.network))(params, sig2)
    np.testing.assert_allclose(acts(theta), by_hand, rtol=0, atol=1e-6)
    # a history under the default delay line is a mistake
    with pytest.raises(ValueError, match="allowed"):
        evaluate.signals(_ec(), q2.key, n, sets, None, tail)


def test_ea_carries_each_individuals_delay_line():
    ec = _ec(delay_line="carried", steps=20)
    seen = []

    def fitness(theta, key, set_index=None, fresh=None, history=None):
        seen.append(history)
        return -jnp.sum(theta**2, axis=1)

    cfg = ea.EAConfig(pop_size=3, n_children=2)
    tail = functools.partial(evaluate.signal_tail, ec)
    alg = ea.make(cfg, lambda k: evaluate.init_theta(k, ec), n_sets=3, signal_tail=tail)
    state = alg.start(jax.random.key(0), fitness)
    np.testing.assert_array_equal(seen[0], 0.0)  # the initial population is new: zeros
    ask, tell, tail = jax.jit(alg.ask), jax.jit(alg.tell), jax.jit(tail)
    for g in range(3):
        q = ask(state, jax.random.key(g + 1))
        np.testing.assert_array_equal(q.history[:3], state.tails)  # survivors: their lines
        np.testing.assert_array_equal(q.history[3:], 0.0)  # children: zeros
        f = fitness(q.candidates, q.key, q.set_index, q.fresh, q.history)
        state, _ = tell(state, q, f)
        order = np.argsort(-np.asarray(f), kind="stable")[:3]
        np.testing.assert_array_equal(state.tails, tail(q)[order])
    assert state.tails.shape == (3, 17, 2) and np.abs(np.asarray(state.tails)).max() > 0.1


# --- selection values ------------------------------------------------------------------


def test_fresh_selection_uses_the_reevaluated_values_by_hand():
    cfg = ea.EAConfig(pop_size=3, n_children=2, mutation_sigma=0.0)
    alg = ea.make(cfg, lambda k: jax.random.normal(k, (4,)), selection_values="fresh")
    assert alg.init_ask is None and alg.pre_ask is not None  # no separate initial evaluation
    state = alg.init(jax.random.key(0))
    key = jax.random.key(1)
    q0 = alg.pre_ask(state, key)
    np.testing.assert_array_equal(q0.candidates, state.population)
    np.testing.assert_array_equal(q0.fresh, True)  # never evaluated: new individuals
    state = alg.pre_tell(state, q0, jnp.array([0.0, 0.0, 1.0]))  # shifted weights [0, 0, 1]
    q1 = alg.ask(state, key)
    assert q1.candidates.shape == (2, 4)  # only the children are evaluated now
    np.testing.assert_array_equal(q1.candidates, state.population[jnp.array([2, 2])])
    np.testing.assert_array_equal(q1.fresh, True)
    pop = state.population
    state, m = alg.tell(state, q1, jnp.array([-0.5, -0.25]))
    # merged [0, 0, 1, -.5, -.25] sorted: parents 2, 0, 1 (stable), the children out
    np.testing.assert_array_equal(state.population, pop[jnp.array([2, 0, 1])])
    np.testing.assert_array_equal(state.fitness, [1.0, 0.0, 0.0])
    assert float(m.best) == 1.0 and float(m.mean) == pytest.approx(0.25 / 5)
    assert int(m.evaluations) == 5  # over all the generation's evaluations
    # next generation: survivors re-evaluated (not new), on a key of their own
    pop = state.population
    key = jax.random.key(2)
    q2 = alg.pre_ask(state, key)
    np.testing.assert_array_equal(q2.fresh, False)
    k_pre, k_eval = (jax.random.key_data(x.key) for x in (q2, alg.ask(state, key)))
    assert not np.array_equal(k_pre, k_eval)
    state = alg.pre_tell(state, q2, jnp.array([-1.0, -1.0, 3.0]))
    q3 = alg.ask(state, key)
    # the previous values [1, 0, 0] would select index 0 only; the fresh ones select 2
    np.testing.assert_array_equal(q3.candidates, pop[jnp.array([2, 2])])
    assert not np.array_equal(pop[2], pop[0])


def test_fresh_selection_two_dependent_evaluations_per_generation_under_scan():
    calls = []

    def fitness(theta, key, set_index=None, fresh=None):
        calls.append(theta.shape[0])
        return -jnp.sum((theta - 1.0) ** 2, axis=1) + 0.1 * jax.random.normal(key, theta.shape[:1])

    cfg = ea.EAConfig(pop_size=4, n_children=3, mutation_sigma=0.2)
    alg = ea.make(cfg, lambda k: jax.random.normal(k, (5,)), selection_values="fresh")
    state = alg.start(jax.random.key(0), fitness)
    assert calls == []  # the initial population is evaluated by the first generation
    step = functools.partial(alg.step, fitness=fitness)
    state, m = jax.lax.scan(step, state, jax.random.split(jax.random.key(1), 30))
    assert calls == [4, 3]  # traced once: the re-evaluation, then the children
    np.testing.assert_array_equal(m.evaluations, 7)
    assert bool(jnp.all(state.evaluated)) and float(m.best[-1]) > float(m.best[0])


def _fake_simulate(sizes):
    def simulate(config, ep):
        sizes.append(ep.actions.shape[0])
        ret = jnp.sum(ep.actions[:, :, 0], axis=1) - jnp.sum(ep.actions[:, :, 1:] ** 2, axis=(1, 2))
        zero = jnp.zeros_like(ret)
        return evaluate.Outcome(ret, zero, ep.set_index, zero)

    return simulate


def test_trainer_runs_the_pre_evaluations_in_a_call_of_their_own(monkeypatch):
    ec = _ec(steps=20, delay_line="carried", start_phase="fixed")
    tail = functools.partial(evaluate.signal_tail, ec)
    init = functools.partial(evaluate.init_theta, config=ec, clamp=False)
    fresh = ea.make(
        ea.EAConfig(pop_size=3, n_children=2),
        init,
        functools.partial(evaluate.project, ec),
        selection_values="fresh",
        signal_tail=tail,
    )
    pi = pibb.make(pibb.PIBBConfig(n_rollouts=4), init)
    configs = [type("Member", (), {"eval_config": ec, "alg": a})() for a in (fresh, pi)]
    sizes = []
    monkeypatch.setattr(trainer, "build_algorithm", lambda c: c.alg)
    monkeypatch.setattr(trainer, "essence", lambda c: c)  # each stand-in its own essence
    monkeypatch.setattr(trainer, "structure", lambda c: c)  # and its own structure
    monkeypatch.setattr(evaluate, "simulate", _fake_simulate(sizes))
    _, init_one, chunk_one, _ = trainer._group_functions(tuple(configs), (0, 1))
    raw = jax.random.key_data(jax.random.key(3))
    states = init_one(raw)
    assert sizes == []  # neither member evaluates before the first generation
    states, (m_ea, m_pi) = jax.jit(lambda s: chunk_one(s, 3))(states)
    assert sizes == [3, 2 + 4]  # the EA's re-evaluation alone, then everyone's
    np.testing.assert_array_equal(m_ea.evaluations, 5)

    # the group computes what the EA's own step computes with the same evaluation
    def fitness(theta, key, set_index=None, fresh=None, history=None):
        ep = evaluate.episodes(ec, theta, key, set_index, fresh, history)
        return evaluate.simulate(ec, ep).ret

    alone = fresh.init(jax.random.fold_in(jax.random.wrap_key_data(raw), 0))
    step = jax.jit(functools.partial(fresh.step, fitness=fitness))
    for g in range(3):
        key = jax.random.fold_in(jax.random.fold_in(jax.random.wrap_key_data(raw), 1), g)
        alone, m = step(alone, key)
        np.testing.assert_allclose(m.best, m_ea.best[g], rtol=1e-6)
    np.testing.assert_allclose(alone.population, states[0].alg.population, rtol=1e-6)
    np.testing.assert_allclose(alone.tails, states[0].alg.tails, rtol=1e-6)


# --- defaults and composition ----------------------------------------------------------


def test_defaults_add_nothing_to_the_ea_state():
    alg = ea.make(ea.EAConfig(pop_size=3, n_children=2), lambda k: jax.random.normal(k, (4,)))
    explicit = ea.make(
        ea.EAConfig(pop_size=3, n_children=2),
        lambda k: jax.random.normal(k, (4,)),
        selection="shifted",
        selection_values="previous",
        mutation_draw="distinct",
        signal_tail=None,
    )

    def fitness(theta, key, set_index=None, fresh=None):
        return -jnp.sum(theta**2, axis=1) + jax.random.normal(key, theta.shape[:1])

    s1, s2 = (a.start(jax.random.key(0), fitness) for a in (alg, explicit))
    # a checkpoint of an existing run has these leaves and no others
    assert jax.tree_util.tree_structure(s1) == jax.tree_util.tree_structure(
        ea.EAState(s1.population, s1.fitness)
    )
    assert alg.pre_ask is None and alg.init_ask is not None
    for g in range(3):
        s1, m1 = alg.step(s1, jax.random.key(g + 1), fitness)
        s2, m2 = explicit.step(s2, jax.random.key(g + 1), fitness)
        np.testing.assert_array_equal(s1.population, s2.population)
        np.testing.assert_array_equal(m1.best, m2.best)
    q = alg.ask(s1, jax.random.key(9))
    assert q.history is None and q.candidates.shape == (5, 4)
    ec = _ec(noise_placement="state", start_phase="fixed")
    assert (ec.noise_start, ec.delay_line) == ("window", "history")
    theta = jnp.zeros((3, evaluate.dim(ec)))
    a = evaluate.episodes(ec, theta, jax.random.key(1), None, jnp.array([True, False, True]))
    b = evaluate.episodes(
        dataclasses.replace(ec, noise_start="window", delay_line="history"),
        theta,
        jax.random.key(1),
        None,
        jnp.array([True, False, True]),
        None,
    )
    for x, y in zip(a, b, strict=True):
        np.testing.assert_array_equal(x, y)


@pytest.mark.parametrize(
    "kwargs",
    [dict(selection="roulette"), dict(selection_values="now"), dict(mutation_draw="unique")],
)
def test_unknown_switch_values_raise(kwargs):
    with pytest.raises(ValueError, match="allowed"):
        ea.make(ea.EAConfig(), lambda k: jnp.zeros(3), **kwargs)


@pytest.mark.parametrize("kwargs", [dict(noise_start="later"), dict(delay_line="fifo")])
def test_unknown_eval_switches_raise(kwargs):
    with pytest.raises(ValueError, match="allowed"):
        _ec(**kwargs)


def test_every_authors_switch_composes_under_scan():
    ec = _ec(
        steps=25,
        noise_placement="state",
        start_phase="fixed",
        noise_start="episode",
        delay_line="carried",
    )

    def fitness(theta, key, set_index=None, fresh=None, history=None):
        acts = evaluate.episodes(ec, theta, key, set_index, fresh, history).actions
        return jnp.sum(acts[:, :, 0], axis=1)  # no physics: reward the first actuator

    alg: Algorithm = ea.make(
        ea.EAConfig(pop_size=4, n_children=4, mutation_sigma=0.1),
        functools.partial(evaluate.init_theta, config=ec, clamp=False),
        functools.partial(evaluate.project, ec),
        n_sets=3,
        selection="proportional",
        selection_values="fresh",
        mutation_draw="replacement",
        signal_tail=functools.partial(evaluate.signal_tail, ec),
    )
    state = alg.start(jax.random.key(0), fitness)
    centres = jax.vmap(lambda t: evaluate.unravel(ec, t).centres)(state.population)
    assert np.abs(np.asarray(centres)).max() > rbfn.centre_bound()  # unclamped initial centres
    run = jax.jit(lambda s, k: jax.lax.scan(functools.partial(alg.step, fitness=fitness), s, k))
    state, m = run(state, jax.random.split(jax.random.key(1), 4))
    assert state.population.shape == (4, 160) and state.tails.shape == (4, 17, 2)
    assert state.sets.shape == (4,) and bool(jnp.all(state.evaluated))
    np.testing.assert_array_equal(m.evaluations, 8)
    assert np.all(np.isfinite(np.asarray(m.best))) and np.all(np.isfinite(np.asarray(m.mean)))
    assert np.all(np.diff(np.asarray(state.fitness)) <= 0)  # sorted best first
