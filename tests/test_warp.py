"""The ``warp`` backend (MuJoCo Warp, here on the CPU), ``auto``'s choice, MJX's line search."""

import logging

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from cpgjax import cpg, experiments, morphologies, physics, rbfn, trainer
from cpgjax import halfcheetah as hc
from cpgjax.config import Execution

pytestmark = pytest.mark.slow  # MuJoCo Warp on a CPU compiles its kernels: see README, the fast set

pw = pytest.importorskip("cpgjax.physics.warp", reason="warp-lang is not installed")


def controllers(n, t, key=3, init_mean=-1.0):
    """Actions of random CPG-RBFN controllers on every CPG set, and reset states."""
    keys = jax.random.split(jax.random.key(key), n)
    sig = cpg.batch_signal(keys, cpg.set_table(), jnp.arange(n) % 3, t)
    cfg = rbfn.RBFNConfig(init_mean=init_mean)
    acts = jax.vmap(lambda p, s: rbfn.actions(p, s, cfg))(
        jax.vmap(lambda k: rbfn.init(k, cfg))(keys), sig
    )
    qp, qv = hc.reset_state(keys)
    return acts, qp, qv


def test_buffer_sizes_of_half_cheetah_by_hand():
    # only the floor has conaffinity: 8 capsule-plane pairs, at most 2 contacts each; a
    # pyramidal condim-3 contact has 4 rows, and 6 of the 9 joints are limited
    assert pw.buffer_sizes(hc.HALF_CHEETAH.model()) == (8 * 2, 8 * 2 * 4 + 6)


def test_warp_matches_the_c_engine_over_100_steps():
    # the trainer's initial controllers (weights N(-1, 1)) on every CPG set
    acts, qp, qv = controllers(12, 100)
    c = np.asarray(hc.episode_return(acts, qp, qv, backend="mujoco"))
    w = np.asarray(jax.jit(lambda *x: hc.episode_return(*x, backend="warp"))(acts, qp, qv))
    assert w.dtype == c.dtype and np.all(np.isfinite(w))
    # float32 physics against float64.  Some gaits amplify round-off: the C engine itself
    # moves that far when its start state is nudged by float32's resolution (1e-7).
    chaos = np.abs(np.asarray(hc.episode_return(acts, qp * (1 + 1e-7), qv, backend="mujoco")) - c)
    assert np.all(np.abs(w - c) <= 1e-3 * np.abs(c) + 0.02 + 5 * chaos), (w, c, chaos)
    assert np.median(np.abs(w - c) / np.abs(c)) < 5e-4  # measured: 1.4e-4 (2026-12-15)
    # a second call reuses the captured episodes and computes the same numbers
    again = np.asarray(jax.jit(lambda *x: hc.episode_return(*x, backend="warp"))(acts, qp, qv))
    np.testing.assert_array_equal(w, again)
    # deterministic execution (a GPU's option) computes the same numbers on a CPU
    det = physics.EngineOptions(warp=physics.WarpOptions(deterministic="all"))
    f = jax.jit(lambda *x: hc.episode_return(*x, backend="warp", options=det))
    np.testing.assert_array_equal(w, np.asarray(f(acts, qp, qv)))


@pytest.mark.parametrize("body", ["half_cheetah", "walker2d"])
def test_every_graph_setting_computes_the_same_numbers_on_a_cpu(body):
    # step and episode replay a recorded launch stream (Warp's CPU graphs); none launches
    # each kernel from Python.  Walker2d: per-step terms and episodes that end early
    morph = morphologies.get(body)
    acts, _, _ = controllers(4, 25, init_mean=0.0)  # six outputs: both bodies have six motors
    assert acts.shape[-1] == morph.sizes[2]
    qp, qv = jax.vmap(lambda k: physics.reset_state(k, morph))(
        jax.random.split(jax.random.key(5), 4)
    )
    out = {}
    for graph in physics.WARP_GRAPHS:
        opts = physics.EngineOptions(warp=physics.WarpOptions(graph=graph))
        f = jax.jit(
            lambda *x, o=opts: physics.episode_outcome(*x, morph=morph, backend="warp", options=o)
        )
        ret, terms = f(acts, qp, qv)
        out[graph] = np.asarray(ret), np.asarray(terms.steps)
    for graph in ("episode", "none"):
        np.testing.assert_array_equal(out[graph][0], out["step"][0])
        np.testing.assert_array_equal(out[graph][1], out["step"][1])
    assert np.all(np.isfinite(out["step"][0]))
    if morph.terminate_when_unhealthy:
        assert np.any(out["step"][1] < 25)


def test_determinism_is_part_of_a_warp_runs_fingerprint_only():
    from cpgjax import config

    det = physics.EngineOptions(warp=physics.WarpOptions(deterministic="all"))
    for backend, differs in (("warp", True), ("mujoco", False)):
        a, b = (experiments.config("nominal", "ea", backend=backend, engine=e)
                for e in (physics.EngineOptions(), det))  # fmt: skip
        assert (config.numbers(a) != config.numbers(b)) is differs
    assert pw.determinism_bits("all") == 7 and pw.determinism_bits("none") == 0


def test_warp_under_vmap_is_one_batch():
    acts, qp, qv = controllers(6, 20)
    f = jax.jit(jax.vmap(lambda a, p, v: hc.episode_return(a, p, v, backend="warp")))
    r = np.asarray(f(acts.reshape(2, 3, 20, 6), qp.reshape(2, 3, 9), qv.reshape(2, 3, 9)))
    flat = np.asarray(jax.jit(lambda *x: hc.episode_return(*x, backend="warp"))(acts, qp, qv))
    np.testing.assert_array_equal(r.reshape(-1), flat)


def test_diverged_and_overflowed_episodes_are_nan(monkeypatch, caplog):
    a = jnp.zeros((2, 5, 6))
    qv = jnp.zeros((2, 9)).at[0].set(1e30)  # the first blows up, the second is fine
    f = jax.jit(lambda a, p, v: hc.episode_return(a, p, v, backend="warp"))
    r = np.asarray(f(a, jnp.zeros((2, 9)), qv))
    assert np.isnan(r[0]) and np.isfinite(r[1])

    # buffers for one contact and one constraint row per world: a falling cheetah needs more
    acts, qp, qv = controllers(5, 30, key=4)
    monkeypatch.setattr(pw, "buffer_sizes", lambda m: (1, 1))
    monkeypatch.setattr(pw, "_EPISODES", {})  # new data, sized by the patched function
    monkeypatch.setattr(pw, "_WARNED", type(pw._WARNED)())
    with caplog.at_level(logging.WARNING, logger="cpgjax.physics.warp"):
        r = np.asarray(jax.jit(lambda *x: hc.episode_return(*x, backend="warp"))(acts, qp, qv))
    assert np.all(np.isnan(r))
    assert "overflowed in 5 episode(s)" in caplog.text


def test_trainer_on_warp_resumes_exactly(resumes_exactly):
    config = experiments.config("nominal", "pibb", generations=4, steps=15, backend="warp")
    (whole,), _ = resumes_exactly([config], 2, execution=Execution(chunk=2))
    assert np.all(np.isfinite(whole.best))


def test_trainer_on_warp_groups_exactly():
    # two members in one MuJoCo Warp batch compute what each computes alone (on a CPU)
    members = [
        experiments.config(e, "pibb", generations=2, steps=10, backend="warp")
        for e in ("nominal", "alternating_noisy")
    ]
    _, together = trainer.make_group(members).train([0])
    for m, t in zip(members, together, strict=True):
        _, alone = trainer.make_train(m).train([0])
        np.testing.assert_array_equal(np.asarray(t.best), np.asarray(alone.best))


@pytest.mark.parametrize(
    "platform,importable,expected",
    [
        ("cpu", True, "mujoco"),
        ("cpu", False, "mujoco"),
        ("gpu", True, "warp"),
        ("gpu", False, "mujoco"),
        ("tpu", False, "mjx"),
    ],
)
def test_auto_picks_the_fastest_engine_measured(platform, importable, expected):
    backend, why = physics.choose_backend(platform, lambda: importable)
    assert backend == expected and why


def test_auto_on_this_host_and_warp_without_warp_lang(monkeypatch):
    assert physics.resolve("auto") == physics.choose_backend()
    monkeypatch.setattr(physics, "_warp_importable", lambda: False)
    with pytest.raises(ValueError, match="backend 'warp' needs the warp-lang package"):
        physics.resolve("warp")


def test_mjx_while_linesearch_is_bit_identical_to_mjx_own():
    from cpgjax.physics import mjx as pm

    if not pm.linesearch_swap_supported():
        pytest.skip(f"mujoco-mjx {pm._mjx_version()} is not one the swap was tested on")
    acts, qp, qv = controllers(4, 12)
    out = {}
    for flag in (False, True):
        opts = pm.MJXOptions(while_linesearch=flag)
        out[flag] = np.asarray(
            jax.jit(lambda *x, o=opts: pm.final_x(*x, hc.HALF_CHEETAH, o))(acts, qp, qv)
        )
    np.testing.assert_array_equal(out[True], out[False])
    assert np.all(np.isfinite(out[True]))


def test_engine_options_are_configuration_not_process_state():
    from cpgjax.config import fingerprint_of
    from cpgjax.physics import mjx as pm

    few = physics.EngineOptions(mjx=physics.MJXOptions(iterations=3, ls_iterations=2))
    assert (
        pm.model(hc.HALF_CHEETAH, few.mjx).opt.iterations,
        pm.model(hc.HALF_CHEETAH).opt.iterations,
    ) == (3, 100)
    base = experiments.config("nominal", "ea", backend="mjx")
    cut = experiments.config("nominal", "ea", backend="mjx", engine=few)
    assert cut.eval_config.engine == few and base.eval_config.engine == physics.EngineOptions()
    fp = fingerprint_of([cut], [0])
    assert fp["members"][0]["engine"]["mjx"]["iterations"] == 3
    assert fp["digest"] != fingerprint_of([base], [0])["digest"]
    # on the C engine the mjx settings change nothing, so they do not change the fingerprint
    c_base = experiments.config("nominal", "ea", backend="mujoco")
    c_cut = experiments.config("nominal", "ea", backend="mujoco", engine=few)
    assert fingerprint_of([c_base], [0]) == fingerprint_of([c_cut], [0])
    with pytest.raises(ValueError, match="iterations=0 is out of range"):
        physics.MJXOptions(iterations=0)


def test_a_run_left_on_warp_continues_on_the_c_engine(tmp_path, capsys):
    """``study --backend mujoco --continue-from warp``: the C engine takes a run over where
    MuJoCo Warp left it (its generations kept bit for bit, warp's folder left as it was),
    the folder says so, and the report keeps it out of the engine check."""
    import csv
    import json

    from cpgjax import config, report, study

    tiny = ["noise", "--seeds", "1", "--generations", "3", "--steps", "15", "--only", "paper",
            "--chunk", "1", "--quiet", "--out", str(tmp_path)]  # fmt: skip
    assert study.main([*tiny, "--backend", "warp", "--budget-minutes", "1e-6"]) == 3
    root = tmp_path / "noise-1seeds-3gens-15steps"
    warp, c = root / "warp" / "paper", root / "mujoco" / "paper"
    before = {p: p.read_bytes() for p in warp.rglob("*") if p.is_file()}
    on_c = [*tiny, "--backend", "mujoco", "--continue-from", "warp"]
    assert study.main([*on_c, "--list"]) == 0
    (row,) = [ln for ln in capsys.readouterr().out.splitlines() if ln.startswith("noise ")]
    assert "continues warp at 1" in row and not c.exists()
    assert study.main(on_c) == 0
    assert {p: p.read_bytes() for p in warp.rglob("*") if p.is_file()} == before
    saved = json.loads((c / "config.json").read_text())
    digest = config.fingerprint(config.from_json(json.loads((warp / "config.json").read_text())))
    assert saved["continued_from"] == {"engine": "warp", "generation": 1,
                                       "fingerprint": digest["digest"]}  # fmt: skip
    assert all(m["backend"] == "mujoco" for m in saved["members"])

    def rows(folder, generation):
        with open(folder / "metrics.csv") as f:
            return [r for r in csv.DictReader(f) if int(r["generation"]) == generation]

    assert rows(c, 1) == rows(warp, 1) and len(rows(c, 3)) == 2  # EA and PI^BB, seed 0
    assert json.loads((c / "summary.json").read_text())["generations"] == 3
    # finished, it trains no more; the report names both engines and leaves the pair out
    assert study.main(on_c) == 0 and "0 run(s) finished now; 1 of 1" in capsys.readouterr().out
    records = report.discover([root])
    (r,) = [r for r in records if r.folder == c]
    assert "mujoco (1-1 on warp)" in r.reading
    assert report.engines_table(records) == []
    assert report.superseded(records) == {warp}  # the claims speak of the continuation only
