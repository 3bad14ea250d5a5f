import dataclasses
import logging

import jax
import numpy as np
import pytest

from cpgjax import checkpoints, config, experiments, runner, traced, trainer, versions
from cpgjax.algorithms import ea, pibb, registry
from cpgjax.config import Execution

STEPS = 40


def cfg(alg="ea", exp="alternating_noisy", gens=6, **kw):
    kw = dict(generations=gens, steps=STEPS, backend="mujoco") | kw
    return experiments.get(exp).config(alg, **kw)


@pytest.mark.parametrize("alg", ["ea", "pibb"])
def test_same_seed_bit_identical_and_chunking_invisible(alg):
    tr = trainer.make_train(cfg(alg))
    s1, m1 = tr.train([3, 4])
    s2, m2 = tr.run_chunk(tr.run_chunk(tr.init([3, 4]), 3)[0], 3)  # one more program, not two
    trainer.forget()  # built and compiled anew
    tr_again = trainer.make_train(cfg(alg))
    assert tr_again is not tr
    s3, m3 = tr_again.train([3, 4])
    np.testing.assert_array_equal(np.asarray(m1.best), np.asarray(m3.best))
    np.testing.assert_array_equal(np.asarray(m1.best)[:, 3:], np.asarray(m2.best))
    np.testing.assert_array_equal(np.asarray(tr.best(s1)), np.asarray(tr.best(s2)))
    np.testing.assert_array_equal(np.asarray(tr.best(s1)), np.asarray(tr_again.best(s3)))


def test_a_second_build_of_the_same_configurations_is_the_first():
    a = trainer.make_group([cfg("ea"), cfg("pibb")])
    assert trainer.make_group((cfg("ea"), cfg("pibb"))) is a  # compiled once per process
    assert trainer.make_group([cfg("pibb"), cfg("ea")]) is not a
    assert trainer.make_train(cfg("ea")) is trainer.make_train(cfg("ea"))
    others = [trainer.make_train(cfg("ea", gens=g)) for g in range(1, trainer.BUILT_KEPT + 1)]
    assert trainer.make_train(cfg("ea", gens=trainer.BUILT_KEPT)) is others[-1]
    # other lengths and labels: other trainers, one set of programs (no algorithm reads the
    # length; train() runs each trainer's own)
    ea = trainer.make_train(cfg("ea"))
    assert all(t.run_chunk is ea.run_chunk and t.init is ea.init for t in others)
    assert {t.config.generations for t in others} == set(range(1, trainer.BUILT_KEPT + 1))
    relabelled = dataclasses.replace(cfg("ea"), experiment="another label")
    assert trainer.make_train(relabelled).run_chunk is ea.run_chunk
    assert trainer.make_train(cfg("ea", steps=STEPS + 1)).run_chunk is not ea.run_chunk
    short = trainer.make_group([cfg("ea", gens=2), cfg("pibb", gens=3)])
    assert short.run_chunk is trainer.make_group([cfg("ea"), cfg("pibb")]).run_chunk
    with pytest.raises(ValueError, match="train\\(\\) needs members of one length"):
        short.train([0])
    assert trainer.make_group([cfg("ea"), cfg("pibb")]) is not a  # the oldest went first
    trainer.forget()
    assert trainer.make_train(cfg("ea", gens=1)) is not others[0]


def test_seeds_differ_and_shapes():
    tr = trainer.make_train(cfg("ea"))
    s, m = tr.train([0, 1, 2])
    assert m.best.shape == (3, 6) and tr.best(s).shape == (3, 160)
    assert len({float(b) for b in np.asarray(m.best[:, 0])}) == 3
    assert np.all(np.asarray(s.generation) == 6)


def test_fixed_centres_dimension():
    assert trainer.make_train(cfg("ea", "nominal_fixed")).best(
        trainer.make_train(cfg("ea", "nominal_fixed")).init([0])
    ).shape == (1, 120)
    assert trainer.make_train(cfg("pibb", "nominal")).best(
        trainer.make_train(cfg("pibb", "nominal")).init([0])
    ).shape == (1, 120)


def test_run_chunk_does_not_recompile():
    tr = trainer.make_train(cfg("pibb"))
    s = tr.init([0])
    s, _ = tr.run_chunk(s, 2)
    n = tr.run_chunk._cache_size()
    s, _ = tr.run_chunk(s, 2)
    s, _ = tr.run_chunk(s, 2)
    assert tr.run_chunk._cache_size() == n == 1


def test_seed_batch_matches_single_seed():
    tr = trainer.make_train(cfg("ea"))
    _, both = tr.train([5, 6])
    _, alone = tr.train([6])
    np.testing.assert_allclose(np.asarray(both.best[1]), np.asarray(alone.best[0]), rtol=1e-5)


@pytest.mark.parametrize("alg", ["ea", "pibb"])
def test_learning_on_half_cheetah(alg):
    # fixed seeds, deterministic: improvement of the best over a short run on real physics
    settings = ea.EAConfig(mutation_sigma=0.05) if alg == "ea" else None
    c = experiments.get("nominal").config(
        alg, generations=25, steps=100, backend="mujoco", settings=settings
    )
    _, m = trainer.make_train(c).train([0, 1])
    best = np.asarray(m.best)
    assert np.all(best[:, -5:].mean(axis=1) > best[:, :5].mean(axis=1) + 2.0)


def test_resume_equals_uninterrupted(tmp_path, monkeypatch, capsys):
    c = cfg("ea", gens=7)
    ex = Execution(chunk=3)
    whole = runner.run(c, [0, 1], tmp_path / "a", execution=ex)
    with pytest.raises(runner.Interrupted):
        runner.run(c, [0, 1], tmp_path / "b", execution=ex, stop_after=4)
    capsys.readouterr()
    resumed = runner.run(c, [0, 1], tmp_path / "b", execution=ex, resume=True)
    np.testing.assert_array_equal(whole.best, resumed.best)
    np.testing.assert_array_equal(whole.mean, resumed.mean)
    np.testing.assert_array_equal(whole.best_params, resumed.best_params)
    assert resumed.wall.shape == (7,) and np.all(np.diff(resumed.wall) >= 0)
    # the same versions: one record, from generation 0, and nothing said about it
    assert [v["from_generation"] for v in resumed.versions] == [0]
    assert resumed.versions[0] == {**versions.record(), "from_generation": 0}
    assert "other versions" not in capsys.readouterr().out
    # resumed under another mujoco: one line, and a second record from where it resumed
    with pytest.raises(runner.Interrupted):
        runner.run(c, [0, 1], tmp_path / "c", execution=ex, stop_after=4)
    real = versions.record()
    monkeypatch.setattr(versions, "record", lambda: {**real, "mujoco": "9.9.9"})
    again = runner.run(c, [0, 1], tmp_path / "c", execution=ex, resume=True)
    said = capsys.readouterr().out
    assert f"mujoco {real['mujoco']} -> 9.9.9" in said and "not a bit copy" in said
    assert [(v["mujoco"], v["from_generation"]) for v in again.versions] == [
        (real["mujoco"], 0), ("9.9.9", 4)]  # fmt: skip
    meta = checkpoints.read_meta(tmp_path / "c", checkpoints.steps(tmp_path / "c")[0])
    assert [v["from_generation"] for v in meta["versions"]] == [0, 4]


def test_checkpoint_from_another_config_and_corruption(tmp_path):
    c = cfg("pibb", gens=2)
    runner.run(c, [0], tmp_path / "ck")
    other = cfg("pibb", gens=2, settings=pibb.PIBBConfig(sigma0=0.1))
    with pytest.raises(
        runner.RunError, match=r"another configuration \(members\[0\].settings.sigma0"
    ):
        runner.run(other, [0], tmp_path / "ck", resume=True)
    with pytest.raises(runner.RunError, match="another configuration"):
        runner.run(c, [0, 1], tmp_path / "ck", resume=True)
    with pytest.raises(runner.NoCheckpoint, match="no checkpoint"):
        checkpoints.load(tmp_path / "missing", None, {})
    for f in (tmp_path / "ck").rglob("*"):
        if f.is_file() and f.stat().st_size > 0:
            f.write_bytes(b"\x00garbage")
    with pytest.raises(runner.RunError, match="damaged|unreadable"):
        runner.run(c, [0], tmp_path / "ck", resume=True)


def test_bad_train_config():
    with pytest.raises(ValueError, match="unknown experiment 'walk'; allowed: nominal_fixed"):
        experiments.get("walk")
    with pytest.raises(ValueError, match="unknown algorithm 'cma'"):
        experiments.get("nominal").config("cma")
    with pytest.raises(ValueError, match="generations=0 is out of range; allowed: 1..1,000,000"):
        experiments.get("nominal").config(generations=0)
    with pytest.raises(ValueError, match="settings='PIBBConfig' is of the wrong type"):
        experiments.get("nominal").config("ea", settings=pibb.PIBBConfig())


def test_group_equals_each_member_alone():
    # one physics call for all members computes exactly what each member computes alone
    members = [
        cfg(a, e, gens=4) for e in ("nominal_fixed", "alternating_noisy") for a in ("ea", "pibb")
    ]
    g = trainer.make_group(members)
    state, metrics = g.train([3, 4])
    for c, m, b in zip(members, metrics, g.best(state), strict=True):
        tr = trainer.make_train(c)
        s1, m1 = tr.train([3, 4])
        np.testing.assert_array_equal(m.best, m1.best)
        np.testing.assert_array_equal(m.mean, m1.mean)
        np.testing.assert_array_equal(b, tr.best(s1))
    assert len({float(m.best[0, -1]) for m in metrics}) == 4  # the members really differ


def _pibb_under_authors_selection(paper):
    authors = config.PROTOCOLS["authors-code"]
    return dataclasses.replace(
        paper, experiment="other", protocol=dataclasses.replace(paper.protocol, **{
            k: getattr(authors, k) for k in registry.get("ea").switches})
    )  # fmt: skip


def test_members_that_differ_in_values_train_as_one_traced_member():
    # the authors' EA, and the same with every traced switch (cpgjax.traced.VALUES) at the
    # paper's value: one structure, traced once with the six switches as flags, and each
    # member computes exactly its own numbers, as trained alone
    authors = cfg("ea", gens=2, protocol=config.PROTOCOLS["authors-code"])
    paper = config.Protocol()
    values = {n: getattr(paper, n) for n in traced.VALUES}
    members = [authors, dataclasses.replace(authors, protocol=dataclasses.replace(
        authors.protocol, **values))]  # fmt: skip
    (kind,) = trainer._kinds([trainer.essence(c) for c in members])
    assert kind.members == (0, 1) and set(kind.flags) == set(traced.VALUES)
    state, metrics = trainer.make_group(members).train([3, 4])
    for c, s, m in zip(members, state, metrics, strict=True):
        s1, m1 = trainer.make_train(c).train([3, 4])
        jax.tree_util.tree_map(np.testing.assert_array_equal, (s, m), (s1, m1))
    assert float(metrics[0].mean[0, -1]) != float(metrics[1].mean[0, -1])  # they differ


def test_members_of_one_essence_train_once_in_a_group(monkeypatch):
    # PI^BB reads none of the EA's own switches: under the authors' selection and CPG
    # assignment it is the paper's PI^BB; a group told that their states are equal
    # simulates it once, and both members get exactly the numbers of PI^BB alone
    paper = cfg("pibb", "nominal_fixed", gens=4)
    other = _pibb_under_authors_selection(paper)
    assert other != paper and trainer.essence(other) == trainer.essence(paper)
    ea_paper = cfg("ea", "nominal_fixed", gens=4)
    ea_other = dataclasses.replace(ea_paper, protocol=other.protocol)
    assert trainer.distinct([paper, ea_paper, other, ea_other]) == tuple(
        trainer.essence(c) for c in (paper, ea_paper, ea_other)
    )
    with pytest.raises(ValueError, match=r"same\[1\]=0"):
        trainer.make_group([paper, ea_paper], same=(0, 0))  # not one essence
    calls = []
    simulate = trainer.evaluate.simulate

    def counted(c, ep):
        calls.append(ep.actions.shape[0])
        return simulate(c, ep)

    monkeypatch.setattr(trainer.evaluate, "simulate", counted)
    state, metrics = trainer.make_group([paper, other], same=(0, 0)).train([3, 4])
    width = trainer.build_algorithm(paper).evaluations_per_step
    assert calls == [width]  # traced once: one member's episodes per generation
    monkeypatch.undo()
    s1, m1 = trainer.make_train(paper).train([3, 4])
    for m in metrics:
        np.testing.assert_array_equal(m.best, m1.best)
        np.testing.assert_array_equal(m.mean, m1.mean)


def test_the_runner_shares_equal_states_only(tmp_path):
    # three parts of one essence: one resumed at generation 2, two new; the new ones train
    # once (their states are equal), the resumed one apart, and each ends with the numbers
    # of the member trained alone
    paper = cfg("pibb", "nominal_fixed", gens=4)
    other = _pibb_under_authors_selection(paper)
    with pytest.raises(runner.Interrupted):
        runner.run(paper, [3, 4], tmp_path / "a", stop_after=2)
    parts = [runner.Part(tmp_path / d, (c,)) for d, c in (("a", paper), ("b", other), ("c", paper))]
    starts = []
    out = runner.run_parts(parts, [3, 4], resume=True, progress_fn=starts.append)
    alone = runner.run(paper, [3, 4], tmp_path / "alone")
    for (r,) in out:
        np.testing.assert_array_equal(r.best, alone.best)
        np.testing.assert_array_equal(r.best_params, alone.best_params)
    width = trainer.build_algorithm(paper).evaluations_per_step
    start = next(e for e in starts if e.kind == "start")
    assert start.worlds == 2 * width * 2  # the resumed part and the two new ones once


def test_group_evaluates_every_members_first_population_in_one_call(monkeypatch):
    calls = []
    simulate = trainer.evaluate.simulate

    def counted(c, ep):
        calls.append(ep.actions.shape)
        return simulate(c, ep)

    monkeypatch.setattr(trainer.evaluate, "simulate", counted)
    members = [cfg("ea", "nominal_fixed", gens=1), cfg("pibb", gens=1), cfg("ea", gens=1)]
    states = trainer.make_group(members).init([0])
    assert calls == [(20, STEPS, 6)]  # both EA populations (10 each), nothing for PI^BB
    for c, s in zip(members, states, strict=True):
        alone = trainer.make_train(c).init([0])
        jax.tree_util.tree_map(np.testing.assert_array_equal, s, alone)


def test_group_resume_equals_uninterrupted(tmp_path, resumes_exactly):
    members = [cfg("ea", gens=5), cfg("pibb", "nominal", gens=5)]
    resumes_exactly(members, 3, execution=Execution(chunk=2))
    with pytest.raises(runner.RunError, match="another configuration"):
        runner.run_group(members[::-1], [0], tmp_path / "cut", resume=True)


def test_bad_group():
    with pytest.raises(ValueError, match="at least one configuration"):
        trainer.make_group([])
    with pytest.raises(ValueError, match="steps=20 of nominal/pibb differs from 40"):
        trainer.make_group([cfg("ea"), cfg("pibb", "nominal", steps=20)])
    with pytest.raises(ValueError, match="train\\(\\) needs members of one length"):
        trainer.make_group([cfg("ea"), cfg("ea", "nominal", gens=3)]).train([0])


def test_assess_compiles_once_for_every_noise_level_and_equals_a_direct_rollout():
    import dataclasses

    import jax.numpy as jnp

    from cpgjax import cpg, evaluate

    c = cfg("ea", exp="alternating_noisy", gens=1, steps=20, backend="mujoco")
    ec = c.eval_config
    thetas = jax.vmap(lambda k: evaluate.init_theta(k, ec))(jax.random.split(jax.random.key(1), 2))
    evaluate._assessed.clear_cache()
    key = jax.random.key(7)
    rows = evaluate.assess(ec, thetas, key, episodes=2, noise_levels=(0.0, 0.05, 0.2))
    evaluate.assess(ec, thetas, jax.random.key(8), episodes=2, noise_levels=(0.1,))
    assert evaluate._assessed._cache_size() == 1  # one program: sigma is an input
    # the same numbers, bit for bit, as the jitted rollout whose config carries the level
    n_sets = len(cpg.SET_NAMES)
    theta = jnp.repeat(jnp.repeat(thetas[:, None], n_sets, 1)[:, :, None], 2, 2).reshape(
        -1, thetas.shape[1]
    )
    idx = jnp.broadcast_to(jnp.arange(n_sets)[None, :, None], (2, n_sets, 2)).reshape(-1)
    direct = dataclasses.replace(ec, cpg_sets=cpg.SET_NAMES, noise_sigma=0.05, start_phase="random")
    old = jax.jit(lambda t, k, i: evaluate.rollout(direct, t, k, i))  # sigma a constant
    out = old(theta, jax.random.fold_in(key, 1), idx)
    ret = jnp.reshape(out.ret, (2, n_sets, 2))
    for i, name in enumerate(cpg.SET_NAMES):
        row = next(r for r in rows if r["cpg_set"] == name and r["noise_sigma"] == 0.05)
        assert row["mean_return"] == float(jnp.nanmean(ret[:, i]))


def test_the_first_chunk_compiles_once_beside_the_init(tmp_path, caplog):
    # the runner compiles the first chunk's program in a thread while the initial
    # populations' program compiles; the first chunk waits for it instead of compiling again
    trainer.forget()
    jax.config.update("jax_log_compiles", True)
    try:
        with caplog.at_level(logging.WARNING):
            runner.run(cfg("pibb", "nominal_fixed", gens=2), [0], tmp_path / "a")
    finally:
        jax.config.update("jax_log_compiles", False)
    done = [r.getMessage() for r in caplog.records if "Finished XLA compilation" in r.getMessage()]
    assert len([m for m in done if "jit(chunk_one)" in m]) == 1
    assert len([m for m in done if "jit(init_one)" in m]) == 1


def test_every_protocol_switch_is_read_by_the_evaluation_or_named_by_a_strategy():
    # a strategy is built from its essence: a new switch must say who reads it, or every
    # strategy that does not name it would train with it at its default
    named = set(config.EVALUATION_SWITCHES).union(
        *(s.switches for s in registry.STRATEGIES.values())
    )
    assert {f.name for f in dataclasses.fields(config.Protocol)} == named
    assert set(registry.get("ea").switches).isdisjoint(config.EVALUATION_SWITCHES)
