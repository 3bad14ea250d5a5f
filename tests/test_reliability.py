"""What a careful user runs into: damaged checkpoints and files, odd seeds, refused resumes.

Each probe either gets one line and exit code 2, or a correct result.
"""

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from cpgjax import (
    checkpoints,
    experiments,
    fields,
    folders,
    replay,
    report,
    run,
    runner,
    stats,
    study,
    trainer,
)
from cpgjax import cli as cli_lib
from cpgjax import config as config_lib
from cpgjax.algorithms import registry
from cpgjax.config import Execution

TINY = ["--generations", "3", "--steps", "15", "--seeds", "1", "--eval-episodes", "1"]
TINY += ["--quiet", "--backend", "mujoco", "--algorithm", "pibb"]


def cli(*args):
    return run.main([str(a) for a in args])


def one_line_error(capsys, code, *words):
    err = capsys.readouterr().err.strip()
    assert code == 2, err
    assert len(err.splitlines()) == 1 and "Traceback" not in err, err
    for w in words:
        assert w in err, err
    return err


@pytest.fixture(scope="module")
def finished(tmp_path_factory):
    """A finished tiny run folder (copied by the tests that change it)."""
    out = tmp_path_factory.mktemp("runs") / "alternating"
    assert cli("alternating", *TINY, "--out", out) == 0
    return out


def copy_of(run_dir, tmp_path):
    dst = tmp_path / run_dir.name
    shutil.copytree(run_dir, dst)
    return dst


# -- checkpoints ----------------------------------------------------------------------


def config(gens):
    return experiments.config("nominal", "pibb", generations=gens, steps=10, backend="mujoco")


@pytest.mark.parametrize("target", ["data", "metadata", "digest"])
def test_damaged_newest_checkpoint_falls_back_to_the_valid_one(tmp_path, capsys, target):
    whole = runner.run(config(6), [0], tmp_path / "a", execution=Execution(chunk=1))
    ck = tmp_path / "b"
    runner.run(config(4), [0], ck, execution=Execution(chunk=1, checkpoint_every=1))
    assert sorted(int(p.name) for p in ck.iterdir()) == [3, 4]
    if target == "digest":  # arrays that decode fine but are not what was written
        meta = ck / "4" / "meta" / "metadata"
        m = json.loads(meta.read_text())
        meta.write_text(json.dumps(dict(m, digest="0" * 64)))
    else:  # flip a few bytes of step 4's largest array chunk, or of its metadata
        files = (
            (ck / "4" / "state").rglob("d/*")
            if target == "data"
            else [ck / "4" / "state" / "_METADATA"]
        )
        victim = max((p for p in files if p.is_file()), key=lambda p: p.stat().st_size)
        raw = bytearray(victim.read_bytes())
        for i in range(len(raw) // 2, len(raw) // 2 + 4):
            raw[i] ^= 0xFF
        victim.write_bytes(bytes(raw))
    (ck / "5.orbax-checkpoint-tmp-1234").mkdir()  # what a kill during a write leaves
    resumed = runner.run(config(6), [0], ck, execution=Execution(chunk=1), resume=True)
    assert "resuming from generation 3" in capsys.readouterr().out
    np.testing.assert_array_equal(resumed.best, whole.best)
    np.testing.assert_array_equal(resumed.best_params, whole.best_params)
    # the damaged step and the leftover write are gone; the valid step was never rotated out
    assert sorted(p.name for p in ck.iterdir()) == ["3", "6"]


def test_resume_before_the_first_checkpoint_starts_from_zero(tmp_path, capsys):
    whole = runner.run(config(2), [0], tmp_path / "a")
    (tmp_path / "b" / "1.orbax-checkpoint-tmp-99").mkdir(parents=True)
    resumed = runner.run(config(2), [0], tmp_path / "b", resume=True)
    assert "starting from generation 0" in capsys.readouterr().out
    np.testing.assert_array_equal(resumed.best, whole.best)


def test_digest_changes_with_one_bit():
    state = {"a": np.arange(4, dtype=np.float32)}
    flipped = {"a": state["a"].copy()}
    flipped["a"].view(np.uint32)[2] ^= 1
    assert checkpoints.digest(state, {}) != checkpoints.digest(flipped, {})
    assert checkpoints.digest(state, {}) == checkpoints.digest({"a": state["a"].copy()}, {})


# -- seeds ---------------------------------------------------------------------------------


def test_every_seed_has_its_own_key():
    keys = trainer.seed_keys([0, 1, 2**32, 2**40, 2**64 - 1])
    assert len({tuple(k) for k in keys}) == 5
    np.testing.assert_array_equal(keys[0], [0, 0])  # jax.random.key(0)'s data
    with pytest.raises(ValueError, match=r"seed=18446744073709551616 is out of range"):
        trainer.seed_keys([2**64])
    with pytest.raises(ValueError, match="seed=-1 is out of range"):
        trainer.seed_keys([-1])


@pytest.mark.parametrize(
    "args,words",
    [
        (["--seed", 2**64], ["--seed=18446744073709551616", "2**64"]),
        (["--seeds", 10**9], ["--seeds=1000000000 is out of range", "1..1,000,000"]),
        (["--seeds", 900_000], ["--seeds=900000 asks for", "allowed: --seeds <="]),
        (["--steps", 10**9], ["--steps=1000000000 is out of range", "1,000,000"]),
        (["--generations", 10**12], ["--generations=1000000000000 is out of range"]),
        (["--eval-episodes", 10**9], ["--eval-episodes=1000000000", "allowed"]),
        (["--window", 2**70], ["--window=1180591620717411303424 is out of range"]),
        (["--devices", 2], ["--devices=2 shards seeds over devices", "allowed: --devices 1"]),
        (["--devices", 0], ["--devices=0 is out of range; allowed: 1..65536"]),
        (["--algorithm", "ea,cma"], ["--algorithm: unknown algorithm 'cma'; allowed: ea, pibb"]),
    ],
)
def test_bad_values_are_refused_before_anything_is_written(tmp_path, capsys, args, words):
    out = tmp_path / "run"
    one_line_error(capsys, cli("nominal", *TINY, *args, "--out", out), *words)
    assert not out.exists() or not any(out.iterdir())  # no stub left to block the retry
    if args[0] == "--devices":  # the corrected command runs
        assert cli("nominal", *TINY, "--out", out) == 0


def test_empty_out_is_refused(capsys):
    one_line_error(capsys, cli("nominal", *TINY, "--out", ""), "--out '' is empty")


def test_out_that_cannot_be_written(tmp_path, capsys):
    (tmp_path / "file").write_text("x")
    one_line_error(
        capsys, cli("nominal", *TINY, "--out", tmp_path / "file" / "run"), "file is a file"
    )


# -- resume --------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "args,word",
    [
        (["--steps", "20"], "another configuration"),
        (["--seeds", "2"], "another configuration"),
        (["--algorithm", "both"], "a resumed run keeps its strategies"),
        (["--generations", "2"], "past the requested 2"),
        (["--protocol", "authors-code"], "another configuration"),
        (["--mutation-sigma", "0.02"], "which this run does not train (it trains pibb)"),
        (["--pibb-sigma0", "0.02"], "another configuration (members[0].settings.sigma0"),
    ],
)
def test_refused_resume_changes_nothing(finished, tmp_path, capsys, args, word):
    out = copy_of(finished, tmp_path)
    before = {p.relative_to(out): p.read_bytes() for p in out.rglob("*") if p.is_file()}
    one_line_error(capsys, cli("alternating", "--resume", "--quiet", *args, "--out", out), word)
    after = {p.relative_to(out): p.read_bytes() for p in out.rglob("*") if p.is_file()}
    assert after == before
    assert cli("alternating", "--resume", "--quiet", "--out", out) == 0  # still resumable


def test_protocol_and_settings_are_recorded(finished):
    summary = json.loads((finished / "summary.json").read_text())
    assert summary["protocol"] == fields.to_dict(config_lib.Protocol())
    assert summary["algorithms"]["pibb"]["settings"] == fields.to_dict(
        registry.get("pibb").settings()
    )
    cfg = json.loads((finished / "config.json").read_text())
    assert cfg["format"] == config_lib.FORMAT
    saved = config_lib.from_json(cfg)
    assert saved.members[0].protocol == config_lib.Protocol() and saved.seeds == 1


def test_resume_without_checkpoints_says_so(finished, tmp_path, capsys):
    out = copy_of(finished, tmp_path)
    shutil.rmtree(out / "checkpoints")
    assert cli("alternating", "--resume", "--quiet", "--out", out) == 0
    assert "starting from generation 0" in capsys.readouterr().out


# -- report and replay on damaged files ------------------------------------------------------


def damage(path, how):
    if how == "cut_row":
        text = path.read_text()
        path.write_text(text[: text.rindex("\n", 0, len(text) - 1) + 9])
    elif how == "cut_number":
        text = path.read_text()
        path.write_text(text.rstrip("\n")[:-2])
    elif how == "empty":
        path.write_bytes(b"")
    elif how == "garbled":
        raw = bytearray(path.read_bytes())
        raw[len(raw) // 3 : len(raw) // 3 + 64] = b"\xff" * 64
        path.write_bytes(bytes(raw))
    elif how == "truncated":
        path.write_bytes(path.read_bytes()[: path.stat().st_size // 2])


@pytest.mark.parametrize("how", ["cut_row", "cut_number", "empty"])
def test_report_on_a_damaged_metrics_file(finished, tmp_path, capsys, how):
    runs = tmp_path / "runs"
    out = copy_of(finished, runs)
    damage(out / "metrics.csv", how)
    code = report.main([str(runs), "--no-sweep", "--no-render"])
    one_line_error(capsys, code, "metrics.csv")


def test_report_reads_null_as_nan_and_takes_the_run_window(finished, tmp_path):
    runs = tmp_path / "runs"
    out = copy_of(finished, runs)
    s = json.loads((out / "summary.json").read_text())
    s["algorithms"]["pibb"]["evaluation"][0]["mean_return"] = None
    (out / "summary.json").write_text(json.dumps(s))
    cfg = json.loads((out / "config.json").read_text())
    cfg["execution"]["window"] = 2
    (out / "config.json").write_text(json.dumps(cfg))
    assert report.main([str(runs), "--no-sweep", "--no-render"]) == 0
    text = (runs / "report" / "results.md").read_text()
    assert "(window 2)" in text and "| nan |" in text


@pytest.mark.parametrize("how", ["empty", "garbled", "truncated"])
def test_replay_on_a_damaged_parameter_file(finished, tmp_path, capsys, how):
    out = copy_of(finished, tmp_path)
    damage(out / "best_params_pibb.npz", how)
    code = replay.main([str(out), "--algorithm", "pibb"])
    one_line_error(capsys, code, "best_params_pibb.npz")


# -- statistics -----------------------------------------------------------------------------


def test_confidence_interval_by_hand():
    # sd of 1..5 is sqrt(2.5); t(0.975, 4) = 2.7764
    assert stats.ci95([1, 2, 3, 4, 5]) == pytest.approx(2.7764 * np.sqrt(2.5) / np.sqrt(5), 1e-4)
    # a NaN seed is left out of both the mean and the interval
    s = stats.summary([1, 2, 3, 4, 5, np.nan])
    assert s == {"mean": 3.0, "ci95": pytest.approx(float(stats.ci95([1, 2, 3, 4, 5]))), "n": 5}
    # 31 seeds: t(0.975, 30) = 2.0423, not the normal 1.96
    x = np.arange(31.0)
    assert stats.ci95(x) == pytest.approx(2.0423 * x.std(ddof=1) / np.sqrt(31), 1e-4)
    assert np.isnan(stats.ci95([1.0, np.nan]))


# -- Ctrl-C outside the training loop --------------------------------------------------------


@pytest.mark.slow
def test_ctrl_c_while_compiling_exits_130(tmp_path):
    import os
    import signal
    import subprocess
    import sys

    out = tmp_path / "run"
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    args = [sys.executable, "-m", "cpgjax.run", "nominal", *map(str, TINY), "--out", str(out)]
    proc = subprocess.Popen(
        args, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
    )
    for line in proc.stdout:  # the run has started: it compiles and initialises next
        if line.startswith("backend:"):
            break
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err[-2000:]
    assert "Traceback" not in err and "interrupted" in err


# -- one source of configuration ---------------------------------------------------------


def test_every_setting_is_a_flag_with_the_trees_default(tmp_path):
    import dataclasses

    parser = run.build_parser()
    flags = {o for a in parser._actions for o in a.option_strings}
    for s in registry.STRATEGIES.values():  # every strategy's own settings
        for f in dataclasses.fields(s.settings):
            assert f"--{s.prefix}-{f.name.replace('_', '-')}" in flags
    for f in dataclasses.fields(config_lib.Protocol):
        assert "--" + f.name.replace("_", "-") in flags
    for f in dataclasses.fields(config_lib.Execution):
        assert "--" + f.name.replace("_", "-") in flags
    # no flag given: exactly the tree's defaults (the experiment's where the tree says so)
    args = parser.parse_args(["nominal", "--algorithm", ",".join(registry.STRATEGIES)])
    built = cli_lib.build("nominal", args.algorithm, cli_lib.given(args), None)
    for m in built.members:
        assert m.settings == registry.get(m.strategy).settings()
        assert m == experiments.config("nominal", m.strategy, backend=built.backend)
    assert built.execution == Execution() and built.seed == 0
    assert built.seeds == config_lib.default_seeds(built.backend)
    args = parser.parse_args(["nominal", "--algorithm", "ea,pibb,open_es", "--pibb-sigma0", "0.1",
                              "--open-es-population", "8", "--noise", "state"])  # fmt: skip
    built = cli_lib.build("nominal", args.algorithm, cli_lib.given(args), None)
    by = {m.strategy: m for m in built.members}
    assert by["pibb"].settings.sigma0 == 0.1 and by["open_es"].settings.population == 8
    assert by["ea"].settings == registry.get("ea").settings()
    assert {m.protocol.noise for m in built.members} == {"state"}
    assert all(o.flag in flags for o in cli_lib.options())


def test_bad_strategy_setting_names_its_flag(tmp_path, capsys):
    code = cli(
        "nominal", *TINY, "--algorithm", "ea", "--ea-mutation-fraction", 0, "--out", tmp_path / "r"
    )
    one_line_error(capsys, code, "--ea-mutation-fraction=0.0 is out of range; allowed: (0, 1]")


# -- issue 23: seeds near the top ------------------------------------------------------------


def test_the_largest_seed_trains_and_writes_its_outputs(tmp_path):
    out = tmp_path / "run"
    assert cli("nominal", *TINY, "--seed", 2**64 - 1, "--out", out) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["seeds"] == [2**64 - 1]
    assert np.isfinite(summary["algorithms"]["pibb"]["evaluation"][0]["mean_return"])
    assert np.load(out / "best_params_pibb.npz")["seeds"].tolist() == [2**64 - 1]


def test_final_evaluation_keys_differ_for_every_seed():
    import jax

    from cpgjax import outputs

    seeds = [0, 1, 2**32, 2**32 + 1, 2**64 - 1]
    keys = {s: tuple(jax.random.key_data(outputs.evaluation_key(s)).tolist()) for s in seeds}
    assert keys[0] != keys[2**32]  # folded, not offset: no wrap-around at 2**32
    assert len(set(keys.values())) == len(seeds)
    training = {tuple(k) for k in trainer.seed_keys(seeds).tolist()}
    assert not training & set(keys.values())  # never a training key


# -- issue 23: every signal honoured, from the first instruction -----------------------------

SIGNALLED = ["nominal", "--algorithm", "pibb", "--generations", "6", "--steps", "15", "--seeds",
             "1", "--eval-episodes", "1", "--quiet", "--backend", "mujoco", "--chunk", "1",
             "--checkpoint-every", "1"]  # fmt: skip


def start(module, *args):
    import os
    import subprocess
    import sys

    return subprocess.Popen(
        [sys.executable, "-m", module, *map(str, args)],
        env=dict(os.environ, PYTHONUNBUFFERED="1"),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )


def stopped(proc, code):
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == code, err[-2000:]
    assert "Traceback" not in err, err[-2000:]
    return err


def metrics_and_params(out):
    import csv

    with open(out / "metrics.csv") as f:
        rows = [(r["seed"], r["generation"], r["best"], r["mean"]) for r in csv.DictReader(f)]
    return rows, np.load(out / "best_params_pibb.npz")["theta"]


@pytest.mark.slow
def test_signals_are_honoured_at_every_phase(tmp_path):
    import signal
    import time

    # during the imports: Ctrl-C before the handler's module is even loaded in full
    p = start("cpgjax.run", *SIGNALLED, "--out", tmp_path / "imports")
    time.sleep(0.2)
    p.send_signal(signal.SIGINT)
    assert "interrupted" in stopped(p, 130)
    # compiling and initialising: SIGTERM, what a scheduler sends
    p = start("cpgjax.run", *SIGNALLED, "--out", tmp_path / "compiling")
    for line in p.stdout:
        if line.startswith("backend:"):
            break
    p.send_signal(signal.SIGTERM)
    assert "interrupted" in stopped(p, 143)
    # training: Ctrl-C and SIGTERM soon after the first checkpoint; each stops with a
    # checkpoint, and the folder resumes to the uninterrupted run's numbers
    procs = {}
    for name, sig in (("SIGINT", signal.SIGINT), ("SIGTERM", signal.SIGTERM)):
        procs[name] = start("cpgjax.run", *SIGNALLED, "--out", tmp_path / name), sig
    waiting = dict(procs)
    while waiting:
        for name, (p, sig) in list(waiting.items()):
            if (tmp_path / name / "checkpoints").exists() or p.poll() is not None:
                p.send_signal(sig)
                del waiting[name]
        time.sleep(0.01)
    assert cli(*SIGNALLED, "--out", tmp_path / "whole") == 0
    want = metrics_and_params(tmp_path / "whole")
    for name, (p, sig) in procs.items():
        out = tmp_path / name
        err = stopped(p, 130 if sig == signal.SIGINT else 143)
        assert "checkpoint saved" in err and "--resume" in err, err
        done = checkpoints.steps(out / "checkpoints")[0]
        assert 1 <= done < 6 and not list((out / "checkpoints").glob("*tmp*"))
        assert cli(*SIGNALLED, "--resume", "--out", out) == 0
        got = metrics_and_params(out)
        assert got[0] == want[0]
        np.testing.assert_array_equal(got[1], want[1])


@pytest.mark.slow
def test_ctrl_c_during_a_long_replay_exits_130(finished):
    import signal
    import time

    p = start("cpgjax.replay", finished, "--algorithm", "pibb", "--steps", 100_000)
    assert "stepping half_cheetah for 100000 steps" in p.stderr.readline()  # loaded
    t = time.perf_counter()
    assert p.poll() is None
    p.send_signal(signal.SIGINT)
    assert "stopped" in stopped(p, 130)
    assert time.perf_counter() - t < 15  # the whole replay takes longer


# -- issue 23: a full disk during a checkpoint write ---------------------------------------


@pytest.mark.slow
def test_full_disk_during_a_checkpoint_write_is_one_line(tmp_path):
    import subprocess

    disk = tmp_path / "disk"
    disk.mkdir()
    mounted = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=120k", "tmpfs", str(disk)],
                             capture_output=True)  # fmt: skip
    if mounted.returncode:
        pytest.skip(f"cannot mount a small tmpfs: {mounted.stderr.decode().strip()}")
    try:  # room for config.json, metrics.csv and one checkpoint, not for two
        p = start("cpgjax.run", *SIGNALLED, "--out", disk / "run")
        _, err = p.communicate(timeout=300)
        assert p.returncode == 2, err[-3000:]
        assert len(err.strip().splitlines()) == 1 and "Traceback" not in err, err[-3000:]
        assert "No space left on device while writing checkpoint" in err, err
        assert "continue with --resume" in err
    finally:
        subprocess.run(["umount", str(disk)], check=True)


def test_a_failing_checkpoint_write_raises_one_oserror(tmp_path, capsys, monkeypatch):
    """The same without a small disk: orbax's own JSON write fails at its lowest level."""
    import errno
    import gc
    import logging
    import sys
    import threading
    import time

    from etils import epath

    def full(self, *a, **k):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(type(epath.Path(tmp_path)), "write_text", full)
    names = checkpoints._Quiet.LOGGERS
    before = ({n: logging.getLogger(n).level for n in names},
              (threading.excepthook, sys.excepthook, sys.unraisablehook))  # fmt: skip
    try:
        with pytest.raises(OSError, match="No space left on device while writing checkpoint 1"):
            checkpoints.save(tmp_path / "ck", {"a": np.zeros(3)}, {}, {"generation": 1})
        time.sleep(1.0)  # tensorstore's writes in flight report on their own a moment later
        gc.collect()
        assert capsys.readouterr().err == ""
    finally:  # a failed save keeps orbax quiet for the rest of the process: undo it here
        for n, level in before[0].items():
            logging.getLogger(n).setLevel(level)
        threading.excepthook, sys.excepthook, sys.unraisablehook = before[1]


# -- issue 23: a folder that lost config.json, --force, leftovers of --force -----------------


def test_resume_without_config_json_uses_the_checkpoints_record(finished, tmp_path, capsys):
    out = copy_of(finished, tmp_path)
    original = json.loads((out / "config.json").read_text())
    (out / "config.json").unlink()
    capsys.readouterr()
    one_line_error(capsys, cli("alternating", "--quiet", "--out", out), "already holds a run",
                   "--resume", "--force")  # fmt: skip
    assert cli("alternating", "--resume", "--quiet", "--generations", 4, "--out", out) == 0
    text = capsys.readouterr().out
    assert "has no config.json; resuming with the configuration recorded in its checkpoint " \
        "of generation 3" in text  # fmt: skip
    saved = json.loads((out / "config.json").read_text())
    assert saved["members"][0]["generations"] == 4
    saved["members"][0]["generations"] = 3
    assert saved == original
    summary = json.loads((out / "summary.json").read_text())
    assert summary["generations"] == 4


def test_force_says_what_it_deletes(finished, tmp_path, capsys):
    out = copy_of(finished, tmp_path)
    folders.prepare_out(out, resume=False, force=True)
    line = capsys.readouterr().out.strip()
    assert line == (
        f"cpgjax: --force deletes {out}: best_params_pibb.npz, checkpoints/ "
        "(generation 3), config.json, metrics.csv, reward_curve.png, summary.json"
    )
    assert out.is_dir() and not any(out.iterdir())  # fmt: skip


def test_what_an_interrupted_force_left_is_no_dead_end(tmp_path, capsys):
    out = tmp_path / "run"
    (out / "nominal").mkdir(parents=True)  # an experiment's folder of `all`
    (out / "nominal" / "metrics.csv").write_text("x")
    (out / "reward_curve.png").write_bytes(b"x")
    (out / ".summary.json.k2j3.tmp").write_text("x")  # an atomic write cut short
    (out / "tensorboard").mkdir()
    one_line_error(capsys, cli("all", "--quiet", "--out", out), "holds what is left of a cpgjax",
                   "nothing to resume", "pass --force")  # fmt: skip
    one_line_error(capsys, cli("all", "--resume", "--quiet", "--out", out), "nothing to resume")
    folders.prepare_out(out, resume=False, force=True)
    assert capsys.readouterr().out.strip() == (
        f"cpgjax: --force deletes {out}: .summary.json.k2j3.tmp, nominal/, reward_curve.png, "
        "tensorboard/"
    )
    assert not any(out.iterdir())
    # a folder with files cpgjax never writes is not deleted
    (out / "notes.txt").write_text("mine")
    (out / "metrics.csv").write_text("x")
    one_line_error(capsys, cli("nominal", *TINY, "--force", "--out", out), "--force refused",
                   "notes.txt")  # fmt: skip
    one_line_error(capsys, cli("nominal", *TINY, "--out", out), "not a cpgjax run folder")
    assert (out / "notes.txt").exists()


# -- issue 23: messages that said the wrong thing ------------------------------------------


def test_memory_check_when_even_one_seed_does_not_fit(tmp_path, capsys):
    code = cli("nominal", *TINY[:-2], "--algorithm", "ea", "--ea-pop-size", 100_000,
               "--steps", 1_000_000, "--out", tmp_path / "r")  # fmt: skip
    err = one_line_error(capsys, code, "even --seeds 1 needs about", "allowed: --steps <= ",
                         "a smaller population (--ea-pop-size=100000)")  # fmt: skip
    assert "--seeds <= 0" not in err


def test_resume_of_a_finished_run_whose_checkpoints_were_deleted(finished, tmp_path, capsys):
    out = copy_of(finished, tmp_path)
    shutil.rmtree(out / "checkpoints")
    assert cli("alternating", "--resume", "--quiet", "--out", out) == 0
    text = capsys.readouterr().out
    assert "holds a finished run (3 generations, says its summary.json) but no checkpoint" in text
    assert "no checkpoint to resume" not in text


@pytest.mark.slow
def test_an_unreachable_coordinator_is_one_line(tmp_path):
    import os
    import socket
    import subprocess
    import sys
    import time

    with socket.socket() as s:  # a free port: process 0 waits there for a process 1 that
        s.bind(("127.0.0.1", 0))  # never comes
        port = s.getsockname()[1]
    env = dict(os.environ, CPGJAX_INIT_TIMEOUT="3")
    t = time.perf_counter()
    procs = {
        pid: subprocess.Popen(
            [
                sys.executable,
                "-m",
                "cpgjax.run",
                *SIGNALLED,
                "--out",
                str(tmp_path / str(pid)),
                "--process-id",
                str(pid),
                "--num-processes",
                "2",
                "--coordinator",
                address,
            ],
            env=env,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )  # fmt: skip
        for pid, address in ((1, "127.0.0.1:1"), (0, f"127.0.0.1:{port}"))
    }
    for pid, p in procs.items():
        _, err = p.communicate(timeout=60)
        assert p.returncode == 2, err[-2000:]
        assert len(err.strip().splitlines()) == 1 and "Traceback" not in err, err[-2000:]
        assert ("did not answer in 3 s" if pid else "did not join process 0 in 3 s") in err
    assert time.perf_counter() - t < 60


@pytest.mark.slow
def test_resume_from_a_damaged_checkpoint_prints_only_its_warning(tmp_path):
    """orbax abandons reads in flight when one fails; their late reports stay off stderr
    (before: now and then several tracebacks, "Event loop is closed")."""
    out = tmp_path / "run"
    assert cli(*SIGNALLED, "--generations", 4, "--out", out) == 0
    files = [p for p in (out / "checkpoints" / "4" / "state").rglob("d/*") if p.is_file()]
    victim = max(files, key=lambda p: p.stat().st_size)
    raw = bytearray(victim.read_bytes())
    raw[len(raw) // 2 : len(raw) // 2 + 4] = bytes(b ^ 0xFF for b in raw[len(raw) // 2 :][:4])
    victim.write_bytes(bytes(raw))
    p = start("cpgjax.run", *SIGNALLED, "--resume", "--out", out)
    text, err = p.communicate(timeout=300)
    assert p.returncode == 0, err[-3000:]
    assert "resuming from generation 3" in text
    assert len(err.strip().splitlines()) == 1 and "is damaged" in err, err[-3000:]


@pytest.mark.slow
def test_one_writer_per_run_folder(tmp_path, capsys):
    # a second writer refuses in one line naming the holder; the lock of a SIGKILL'd holder
    # is free again and is taken over; readers take no lock
    out = tmp_path / "run"
    holder = subprocess.Popen(
        [sys.executable, "-c", "import sys; from pathlib import Path; from cpgjax import folders; "
         f"folders.writer_lock(Path({str(out)!r}), 'a test'); print('locked', flush=True); "
         "sys.stdin.read()"],
        stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True,
    )  # fmt: skip
    try:
        assert holder.stdout.readline().strip() == "locked"  # waits on the line, no sleep
        err = one_line_error(capsys, cli("nominal", "--steps", 5, "--generations", 1, "--out", out),
                             f"{out} is being written by process {holder.pid} (a test")  # fmt: skip
        assert "one writer per run folder" in err
        plan = study.plan(experiments.study("paper"), tmp_path / "r", "mujoco", "test")
        with pytest.raises(ValueError, match=f"is being written by process {holder.pid}"):
            study._lock_all([plan[0].folder, out])
        assert folders.writer_lock(plan[0].folder, "again").release() is None  # released
        holder.kill()  # SIGKILL: no clean-up ran
        holder.wait()
        with folders.writer_lock(out, "after the kill"):
            assert f"process {os.getpid()} (after the kill" in (out / folders.LOCK_FILE).read_text()
    finally:
        holder.kill()
        holder.wait()


def test_a_refused_run_leaves_no_lock_in_a_foreign_folder(tmp_path, capsys):
    out = tmp_path / "mine"
    out.mkdir()
    (out / "notes.txt").write_text("not cpgjax's")
    one_line_error(capsys, cli("nominal", "--force", "--out", out), "--force refused")
    assert sorted(p.name for p in out.iterdir()) == ["notes.txt"]


class _Boom:
    """Unpickling this runs a shell command: what a crafted best_params file could hold."""

    def __init__(self, marker):
        self.marker = marker

    def __reduce__(self):
        return (os.system, (f"touch {self.marker}",))


def test_nothing_in_a_crafted_run_folder_is_executed(tmp_path, capsys):
    v2 = Path(__file__).parent / "data" / "v2" / "run_g2"
    marker = tmp_path / "executed"
    # a pickle in best_params: replay (and the report's gait and sweep) refuse it unread
    out = tmp_path / "pickled"
    shutil.copytree(v2, out)
    np.savez(out / "best_params_ea.npz", theta=np.array([_Boom(marker)], dtype=object))
    one_line_error(capsys, replay.main([str(out), "--algorithm", "ea"]), "best_params_ea.npz",
                   "damaged or not an .npz")  # fmt: skip
    # a config.json naming a module where a strategy or body belongs: a name, never imported
    for key, value in (("strategy", "os"), ("body", "subprocess")):
        out = tmp_path / f"named_{key}"
        shutil.copytree(v2, out)
        data = json.loads((out / "config.json").read_text())
        data["members"][0][key] = value
        (out / "config.json").write_text(json.dumps(data))
        one_line_error(capsys, cli("alternating_noisy", "--resume", "--quiet", "--out", out),
                       f"{key}={value!r}")  # fmt: skip
        one_line_error(capsys, replay.main([str(out)]), f"{key}={value!r}")
        code = report.main([str(out), "--no-sweep", "--no-render", "--out", str(tmp_path)])
        one_line_error(capsys, code, f"{key}={value!r}")
    assert not marker.exists()
