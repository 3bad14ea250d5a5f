"""Studies: several run folders train as one program, each resumable on its own."""

import csv
import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest

from cpgjax import costs, experiments, runner, study
from cpgjax.config import Execution, Protocol
from cpgjax.physics import mujoco_c

STEPS = 15


def cfg(alg, gens, **kw):
    return experiments.config("alternating_noisy", alg, generations=gens, steps=STEPS,
                              backend="mujoco", **kw)  # fmt: skip


def test_parts_of_different_lengths_share_each_physics_call(tmp_path, monkeypatch):
    short = (cfg("ea", 2), cfg("pibb", 2))
    long = (cfg("ea", 4, protocol=Protocol(noise="state")), cfg("pibb", 4))
    calls = []
    host = mujoco_c._host_terms

    def counted(morph, dtype, a, *rest):
        calls.append(int(np.prod(a.shape[:-2])))  # episodes in this call (seeds x candidates)
        return host(morph, dtype, a, *rest)

    monkeypatch.setattr(mujoco_c, "_host_terms", counted)
    parts = [runner.Part(tmp_path / "a", short), runner.Part(tmp_path / "b", long)]
    a, b = runner.run_parts(parts, [0], execution=Execution(chunk=1))
    # both EA populations at once, then one call a generation: both runs, then the long one
    assert calls == [20, 60, 60, 30, 30]
    monkeypatch.setattr(mujoco_c, "_host_terms", host)
    for together, members in ((a, short), (b, long)):
        alone = runner.run_group(members, [0], tmp_path / f"alone{len(together[0].wall)}")
        for x, y in zip(together, alone, strict=True):
            np.testing.assert_array_equal(x.best, y.best)
            np.testing.assert_array_equal(x.best_params, y.best_params)


def read(path):
    with open(path) as f:
        return [r[:7] for r in csv.reader(f)]


TINY = ["--seeds", "1", "--generations", "3", "--steps", str(STEPS), "--backend", "mujoco",
        "--only", "paper,state_noise", "--chunk", "1", "--quiet"]  # fmt: skip


def test_a_study_stopped_by_its_budget_resumes_to_the_uninterrupted_numbers(tmp_path, capsys):
    assert study.main(["noise", *TINY, "--out", str(tmp_path / "whole")]) == 0
    cut = tmp_path / "cut"
    assert study.main(["noise", *TINY, "--out", str(cut), "--budget-minutes", "1e-6"]) == 3
    assert "interrupted at generation 1 of 3, 1 of 3 (budget)" in capsys.readouterr().err
    root = "noise-1seeds-3gens-15steps/mujoco"
    for name in ("paper", "state_noise"):
        assert (cut / root / name / "checkpoints").is_dir()
        assert not (cut / root / name / "summary.json").exists()
    # --list reads the pace of a run trained on this host from its own metrics
    with open(cut / root / "paper" / "metrics.csv") as f:
        wall = float(list(csv.reader(f))[-1][7])
    assert study.main(["noise", *TINY, "--out", str(cut), "--list"]) == 0
    assert (f"noise/paper: {wall:,.1f} s a generation here over its generations 1-1 (its metrics, "
            f"with its program's runs): about {wall * 2 / 60:.0f} min for the 2 left") in (
        capsys.readouterr().out)  # fmt: skip
    assert study.main(["noise", *TINY, "--out", str(cut)]) == 0
    for name in ("paper", "state_noise"):
        assert read(cut / root / name / "metrics.csv") == read(
            tmp_path / "whole" / root / name / "metrics.csv"
        )
        summary = json.loads((cut / root / name / "summary.json").read_text())
        assert set(summary["algorithms"]) == {"ea", "pibb"} and "figure" not in summary
        with open(cut / root / name / "metrics.csv") as f:
            wall = float(list(csv.reader(f))[-1][7])  # wall seconds, over both calls
        assert summary["train_seconds"] == pytest.approx(wall, abs=1e-3)
        assert summary["train_seconds_this_session"] is None
        assert [v["from_generation"] for v in summary["versions"]] == [0]  # same versions
        assert not (cut / root / name / "reward_curve.png").exists()  # no images in results/
    # finished runs are skipped: nothing is trained again, nothing changes
    before = (cut / root / "paper" / "metrics.csv").read_bytes()
    assert study.main(["noise", *TINY, "--out", str(cut)]) == 0
    assert "0 run(s) finished now; 2 of 2 finished" in capsys.readouterr().out
    assert (cut / root / "paper" / "metrics.csv").read_bytes() == before


def test_a_budget_that_stops_a_program_names_the_programs_that_wait(tmp_path, monkeypatch):
    """Runs of other seed counts train as another program, after the first: a budget that
    stops the first says how many runs wait their turn."""
    planned = study.plan(experiments.study("noise"), tmp_path, "mujoco", "test",
                         only={"paper", "authors_pibb_30_seeds"})  # fmt: skip
    assert sorted(p.config.seeds for p in planned) == [10, 30]

    def stopped(parts, seeds, **kw):
        raise runner.Interrupted("interrupted at generation 0 of 500 (budget); checkpoint saved")

    monkeypatch.setattr(runner, "run_parts", stopped)
    lines = []
    with pytest.raises(
        runner.Interrupted, match="saved; 1 run\\(s\\) of 1 program\\(s\\) waiting their turn$"
    ):
        study.train(planned, budget_minutes=5, echo=lines.append)
    assert lines == ["cpgjax.study: half_cheetah, 1000-step episodes, 10 seeds: 1 run(s) in one "
                     "program (1 of 2, one after another)"]  # fmt: skip


def test_study_list_and_refusals(tmp_path, capsys):
    assert study.main(["noise", "--list", "--out", str(tmp_path)]) == 0
    text = capsys.readouterr().out
    for run in experiments.study("noise").runs:
        assert run.name in text
    assert "150,100,000" in text and "all" in text  # EA 10.01 M + PI^BB 5 M env steps x 10 seeds
    assert len(experiments.study("noise").runs) == 5 + len(Protocol.__dataclass_fields__)
    # PI^BB alone at 30 seeds (10 rollouts of 1000 steps, 500 epochs), and on the nominal set
    rows = {line.split()[1]: line for line in text.splitlines() if line.startswith("noise ")}
    assert "150,000,000" in rows["authors_pibb_30_seeds"]
    assert "50,000,000" in rows["authors_pibb_nominal_set"]
    for seeds, want in ((10, 30), (1, 1)):  # a scaled-down call's --seeds applies to every run
        (p,) = study.plan(experiments.study("noise"), tmp_path, "mujoco", "test", seeds=seeds,
                          only={"authors_pibb_30_seeds"})  # fmt: skip
        assert p.config.seeds == want
    (p,) = study.plan(experiments.study("noise"), tmp_path, "mujoco", "test",
                      only={"authors_pibb_nominal_set"})  # fmt: skip
    assert [(m.strategy, m.cpg_sets, m.noise_sigma) for m in p.config.members] == [
        ("pibb", ("nominal",), 0.05)
    ]
    for args, words in (
        (["walk"], "unknown study 'walk'; allowed: all, paper, noise"),
        (["paper,walk", "--list"], "unknown study 'walk'"),
        (["noise", "--only", "nope"], "noise has no run 'nope'"),
        (["noise", "--seeds", "0"], "--seeds=0 is out of range; allowed: 1..1,000,000"),
        (["bodies", "--body", "dog", "--list"], "has no run of that body"),
        (["noise", "--continue-from", "gpu", "--list"], "--continue-from 'gpu': allowed: mujoco,"),
        (
            ["noise", "--backend", "mujoco", "--continue-from", "mujoco", "--list"],
            "--continue-from mujoco: the runs train on mujoco; allowed: another engine",
        ),
    ):
        assert study.main([*args, "--out", str(tmp_path)]) == 2
        err = capsys.readouterr().err.strip()
        assert words in err and len(err.splitlines()) == 1, err


def test_a_split_child_pins_every_thread_to_its_cores(tmp_path, monkeypatch, capsys):
    """train_split names each program's cores in CPGJAX_CORES (no code between fork and
    exec), the GPU engine's first and the C engine's the rest; the program pins every
    thread it has to them (in a child: this process keeps its cores), a bad value refused."""
    import os
    import subprocess
    import sys

    cores = sorted(os.sched_getaffinity(0))
    code = ("import os, threading; from cpgjax import study; e = threading.Event(); "
            "t = threading.Thread(target=e.wait); t.start(); study.pin_to_cores(); "
            "print(sorted(os.sched_getaffinity(0)), sorted(os.sched_getaffinity(t.native_id)));"
            " e.set()")  # fmt: skip
    env = dict(os.environ, **{study.CORES_ENV: str(cores[-1])})
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True,
                         text=True, check=True).stdout  # fmt: skip
    assert out.split("] [") == [f"[{cores[-1]}", f"{cores[-1]}]\n"]
    for bad in ("x", "99999"):
        monkeypatch.setenv(study.CORES_ENV, bad)
        assert study.main(["noise", "--list", "--out", str(tmp_path)]) == 2
        err = capsys.readouterr().err.strip()
        assert f"CPGJAX_CORES={bad!r}: allowed: core numbers among" in err, err
    monkeypatch.delenv(study.CORES_ENV)
    started = {}

    class Child:  # what train_split starts, as subprocess.Popen would
        def __init__(self, cmd, env, **kw):
            started[cmd[cmd.index("--backend") + 1]] = env[study.CORES_ENV]
            self.stdout, self.returncode = iter(()), 0

        def poll(self):
            return 0

    monkeypatch.setattr(subprocess, "Popen", Child)
    monkeypatch.setattr(costs, "split", lambda jobs, gpu, rate: {
        j.key: "mujoco" if j.key == ("paper", "nominal") else gpu for j in jobs})  # fmt: skip
    argv = ["paper", "--engines", "warp,mujoco", "--out", str(tmp_path), "--seeds", "1",
            "--generations", "2", "--steps", "5"]  # fmt: skip
    assert study.main(argv) == 0
    gpu = study._split_threads()[0]
    assert started == {"warp": ",".join(map(str, cores[:gpu])),
                       "mujoco": ",".join(map(str, cores[gpu:] or cores))}  # fmt: skip


def test_the_campaign_trains_identical_runs_once(tmp_path, capsys):
    assert study.study_names("all") == ["paper", "strategies", "bodies", "readings", "noise"]
    assert study.study_names("noise,paper,noise") == ["noise", "paper"]
    assert study.main(["all", "--list", "--backend", "mujoco", "--out", str(tmp_path)]) == 0
    rows = {tuple(line.split()[:2]): line for line in capsys.readouterr().out.splitlines()}
    # the paper's alternating_noisy is the noise study's paper reading: the earlier study's
    # folder trains it; the readings' 1000-generation nominal is longer than the paper's
    assert "new" in rows[("paper", "alternating_noisy")]
    assert "same as" in rows[("noise", "paper")] and rows[("noise", "paper")].split()[-3] == "0"
    assert "300,100,000" in rows[("readings", "nominal_1000")]
    totals = [line for key, line in rows.items() if key[0] == "all"]
    assert len(totals) == 1 and "mujoco" in totals[0]
    # a finished run elsewhere is what the duplicate points at
    planned = [
        p
        for name in ("paper", "noise")
        for p in study.plan(
            experiments.study(name), tmp_path, "mujoco", "test", only={"alternating_noisy", "paper"}
        )
    ]
    planned[1].status = "finished"
    study.share_identical(planned)
    assert planned[0].status == f"same as {planned[1].folder}"


def test_walker2d_trains_small_weights_and_keeps_its_paper_init_runs(capsys):
    # the committed paper-init runs still match their study run (fingerprint and all)
    runs = {r.name: r for r in experiments.study("bodies").runs}
    assert runs["walker2d_nominal"].members("mujoco")[0].network.weight_std == 0.1
    assert runs["walker2d_nominal_paper_init"].members("mujoco")[0].network.weight_std is None
    from cpgjax import cli  # the command line keeps the experiment's network under its flags

    assert {m.network.weight_std for m in cli.build("walker2d_nominal", None, {}, None).members
            } == {0.1}  # fmt: skip
    results = Path(__file__).resolve().parents[1] / "results"
    assert study.main(["bodies", "--list", "--backend", "mujoco", "--out", str(results),
                       "--only", "walker2d_nominal_paper_init"]) == 0  # fmt: skip
    (line,) = [x for x in capsys.readouterr().out.splitlines() if "paper_init" in x]
    assert line.split()[3] == "finished", line  # 156 generations, as the study says


@pytest.mark.parametrize("name", ["paper", "noise", "readings", "strategies", "bodies"])
def test_every_study_is_defined(name):
    s = experiments.study(name)
    assert s.runs and len({r.name for r in s.runs}) == len(s.runs)
    for r in s.runs:
        assert r.members("mujoco", generations=2, steps=5)  # builds and validates


def test_the_split_balances_the_gpu_against_the_host_cores():
    from cpgjax import costs

    def job(name, engines=("warp", "mujoco"), body="half_cheetah", gens=500):
        return costs.Job(("s", name), (body, 1000), gens * 300_000, gens, 1000, engines)

    jobs = [job("a"), job("b"), job("c"), job("ant", ("mujoco",), "ant", 10),
            job("started", ("warp",))]  # fmt: skip
    where = costs.split(jobs, "warp", c_rate=200_000)
    assert where[("s", "ant")] == "mujoco" and where[("s", "started")] == "warp"
    # four Half Cheetah runs share each GPU call (about 2.6 ms an env step: 1,300 s); one
    # of them on the cores (750 s) shortens the GPU's program; a second would not
    moved = [k for k in ("a", "b", "c") if where[("s", k)] == "mujoco"]
    assert len(moved) == 1
    gpu = [j for j in jobs if where[j.key] == "warp"]
    cpu = [j for j in jobs if where[j.key] == "mujoco"]
    assert costs.engine_seconds(gpu, "warp", 200_000) == pytest.approx(
        500 * 1000 * (costs.WARP_CALL_S + costs.WARP_WORLD_S * 3000)
    )
    assert costs.engine_seconds(cpu, "mujoco", 200_000) == pytest.approx((150e6 + 3e6) / 2e5)


def test_split_list_pins_started_runs_and_probes_the_c_engine(tmp_path, capsys):
    """--engines warp,mujoco --list on a fresh folder: every run on one of the two engines,
    and each engine's time says where it comes from (the C engine probed here)."""
    assert study.main(["bodies", "--list", "--engines", "warp,mujoco", "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    rows = {tuple(line.split()[:2]): line.split()[2] for line in out.splitlines() if line}
    assert rows[("bodies", "walker2d_nominal")] in ("warp", "mujoco")
    assert "probed here" in out and "fit to one H200" in out
    assert study.main(["bodies", "--engines", "warp", "--list", "--out", str(tmp_path)]) == 2
    assert "allowed: one GPU engine and the C engine" in capsys.readouterr().err


def test_a_split_plan_shares_members_only_on_one_engine(tmp_path, capsys, monkeypatch):
    # the authors' code on the host's cores, its one-switch runs on the GPU: their PI^BB is
    # trained once among them on the GPU, not "with noise/authors_code" on the other engine
    monkeypatch.setattr(costs, "split", lambda jobs, gpu, rate: {
        j.key: "mujoco" if j.key == ("noise", "authors_code") else gpu for j in jobs})  # fmt: skip
    argv = ["noise", "--list", "--engines", "warp,mujoco", "--out", str(tmp_path), "--seeds",
            "1", "--generations", "2", "--steps", "5"]  # fmt: skip
    assert study.main(argv) == 0
    out = capsys.readouterr().out
    engine = {tuple(line.split()[:2]): line.split()[2] for line in out.splitlines() if line}
    assert engine[("noise", "authors_code")] == "mujoco"
    assert engine[("noise", "authors_but_selection")] == "warp"
    assert "pibb with noise/authors_code" not in out
    assert "  noise/authors_but_selection: pibb with noise/authors_but_cpg_assignment" in out


def test_a_member_another_new_run_trains_is_counted_once(tmp_path):
    # PI^BB reads none of the EA's own switches: in the noise study it is the authors'
    # code's PI^BB in every run that reverts one of them, trained once in their program
    planned = study.share_members(
        study.plan(experiments.study("noise"), tmp_path, "mujoco", "test", seeds=1,
                   generations=2, steps=5)
    )  # fmt: skip
    by = {p.run.name: p for p in planned}
    assert by["authors_code"].shared == () and by["authors_but_noise"].shared == ()
    for name in ("authors_but_selection", "authors_but_selection_values",
                 "authors_but_mutation_draw", "authors_but_cpg_assignment"):  # fmt: skip
        assert by[name].shared == (1,), name  # (ea, pibb): its PI^BB is the authors' code's
    assert by["authors_pibb_30_seeds"].shared == (0,)  # one seed here: the same seeds
    assert by["authors_but_selection"].shared_with == ("noise/authors_code",)
    lines = []
    study.list_runs(planned, {"half_cheetah": costs.Rate(1e5, "given")}, echo=lines.append)
    assert (
        "  noise/authors_but_selection: pibb with noise/authors_code (the same computation, "
        "trained once)" in lines
    )
    p = by["authors_but_selection"]
    ea = p.config.members[0]
    from cpgjax import trainer

    alone = runner.env_steps(ea, trainer.build_algorithm(ea), 2)[-1]
    assert p.env_steps == alone and p.worlds == trainer.build_algorithm(ea).evaluations_per_step


def _started(root, engine: str, generations: int):
    """strategies/nominal under ``root`` on ``engine``, as if trained ``generations``
    generations (its config and metrics.csv): its RunFolder."""
    from cpgjax import folders

    (p,) = study.plan(experiments.study("strategies"), root, engine, "test", only={"nominal"})
    rf = folders.RunFolder(p.folder)
    rf.write_config(p.config)
    rows = [f"nominal,{m.strategy},{seed},{g},1.0,1.0,{1000 * g},{0.5 * g}"
            for m in p.config.members for seed in range(10)
            for g in range(1, generations + 1)]  # fmt: skip
    head = "experiment,algorithm,seed,generation,best,mean,env_steps,wall_seconds"
    rf.metrics_file.write_text("\n".join([head, *rows]) + "\n")
    return rf


def test_list_names_a_run_started_on_another_engine(tmp_path, capsys):
    """A run new on this engine but trained on another says where, and that it starts anew."""
    rf = _started(tmp_path, "warp", 7)
    assert study.main(["strategies", "--list", "--backend", "mujoco", "--only", "nominal",
                       "--out", str(tmp_path)]) == 0  # fmt: skip
    out = capsys.readouterr().out
    assert "strategies/nominal: started on another engine (warp at 7, in " in out
    assert "so mujoco starts it anew (--continue-from ENGINE takes an unfinished copy over)" in out
    (again,) = study.plan(experiments.study("strategies"), tmp_path, "warp", "test",
                          only={"nominal"})  # fmt: skip
    assert again.status == "unfinished at 7" and again.elsewhere == ""
    rf.metrics_file.write_text("experiment,algorithm\nnominal")  # damaged: named, nothing stops
    assert study.main(["strategies", "--list", "--backend", "mujoco", "--only", "nominal",
                       "--out", str(tmp_path)]) == 0  # fmt: skip
    assert "started on another engine (warp unreadable, in " in capsys.readouterr().out


def test_a_run_started_on_both_engines_goes_on_on_both(tmp_path, capsys, monkeypatch):
    """A split plan trains each run once, but a run started on the GPU engine and on the C
    engine goes on on both: the host's cores train their copy beside the GPU's."""
    monkeypatch.setattr(study, "c_rates", lambda planned, threads=None: {
        "half_cheetah": costs.Rate(1e5, "given")})  # fmt: skip
    argv = ["strategies", "--list", "--engines", "warp,mujoco", "--only", "nominal",
            "--out", str(tmp_path)]  # fmt: skip

    def engines() -> list[str]:
        assert study.main(argv) == 0
        out = capsys.readouterr().out
        return sorted(line.split()[2] for line in out.splitlines()
                      if line.split()[:2] == ["strategies", "nominal"])  # fmt: skip

    _started(tmp_path, "warp", 7)
    assert engines() == ["warp"]
    c = _started(tmp_path, "mujoco", 3)
    assert engines() == ["mujoco", "warp"]
    # a C copy that continues the GPU's (--continue-from) is no engine check: the GPU's goes on
    cont = {"engine": "warp", "generation": 2, "fingerprint": "0" * 64}
    c.write_config(dataclasses.replace(c.config(), continued_from=cont))
    assert engines() == ["warp"]
