"""One configuration tree: config.json, fingerprint and CLI come from it; old runs migrate."""

import csv
import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from cpgjax import config, experiments, fields, physics, run, versions

DATA = Path(__file__).parent / "data" / "v1"
V2 = Path(__file__).parent / "data" / "v2"


def cli(*args):
    return run.main([str(a) for a in args])


def rows(path):
    with open(path) as f:
        return [r[:7] for r in csv.reader(f)]


def assert_resumed_to(got, fixture):
    """A resumed run's metrics equal the fixture's exactly where the fixture was made
    (its made_on.json: the machine and versions), and to 1e-4 elsewhere: other CPUs and
    versions round float32 otherwise in the sixth digit (tests/data/README.md)."""
    want = rows(fixture / "metrics_g4.csv")
    made_on = json.loads((fixture / "made_on.json").read_text())
    here = versions.record()
    if all(here.get(k) == v for k, v in made_on.items()):
        assert got == want
        return
    assert [r[:4] + r[6:] for r in got] == [r[:4] + r[6:] for r in want]
    num = lambda rs: np.array([[float(x) for x in r[4:6]] for r in rs[1:]])  # noqa: E731
    np.testing.assert_allclose(num(got), num(want), rtol=1e-4, atol=1e-4)


def test_pinned_rows_are_exact_where_made_and_close_elsewhere(monkeypatch):
    want = rows(DATA / "metrics_g4.csv")
    nudged = [r[:5] + [f"{float(r[5]) * (1 + 2e-6):.6g}"] + r[6:] for r in want[1:]]
    made_on = json.loads((DATA / "made_on.json").read_text())
    monkeypatch.setattr(versions, "record", lambda: dict(made_on))  # the machine that made it
    with pytest.raises(AssertionError):
        assert_resumed_to([want[0], *nudged], DATA)
    monkeypatch.setattr(versions, "record", lambda: {**made_on, "cpu_isa": "AVX512"})
    assert_resumed_to([want[0], *nudged], DATA)  # another machine: the sixth digit may move
    far = [r[:5] + [str(float(r[5]) + 0.01)] + r[6:] for r in want[1:]]
    with pytest.raises(AssertionError):
        assert_resumed_to([want[0], *far], DATA)


def test_a_first_format_run_resumes_to_its_own_numbers(tmp_path):
    # tests/data/v1/run_g2 was written before the configuration tree (flat config.json,
    # first-format fingerprints); metrics_g4.csv is the same run carried to 4 generations
    # by that version.  Resumed now, it continues bit for bit.
    out = tmp_path / "run"
    shutil.copytree(DATA / "run_g2", out)
    assert cli("alternating_noisy", "--resume", "--generations", 4, "--quiet", "--out", out) == 0
    assert_resumed_to(rows(out / "metrics.csv"), DATA)
    saved = json.loads((out / "config.json").read_text())
    assert saved["format"] == config.FORMAT and saved["legacy_fingerprint"]["members"]
    assert cli("alternating_noisy", "--resume", "--generations", 5, "--quiet", "--out", out) == 0
    assert len(rows(out / "metrics.csv")) == 1 + 2 * 2 * 5  # and resumes again in the new format


def test_a_format_2_run_resumes_to_its_own_numbers(tmp_path):
    # tests/data/v2: a format-2 run (the authors'-code protocol, every switch on) of 2
    # generations, and the same run carried to 4.  If this fails after a change to the
    # tree, the change altered what a saved run means: bump config.FORMAT and migrate, so
    # that the runs in results/ still resume.
    out = tmp_path / "run"
    shutil.copytree(V2 / "run_g2", out)
    assert cli("alternating_noisy", "--resume", "--generations", 4, "--quiet", "--out", out) == 0
    assert_resumed_to(rows(out / "metrics.csv"), V2)


def test_config_json_round_trip_and_fingerprint():
    members = tuple(
        experiments.config("alternating", s, steps=50, backend="mujoco") for s in ("ea", "pibb")
    )
    run_cfg = config.RunConfig(name="alternating", members=members, seed=3, seeds=4)
    data = json.loads(json.dumps(config.to_json(run_cfg)))
    assert config.from_json(data) == run_cfg
    fp = config.fingerprint(run_cfg)
    assert fp["format"] == config.FORMAT and len(fp["digest"]) == 64
    assert "generations" not in fp["members"][0]  # a run may be continued for longer
    more = tuple(
        experiments.config("alternating", s, steps=50, generations=900, backend="mujoco")
        for s in ("ea", "pibb")
    )
    longer = config.RunConfig(name="alternating", members=more, seed=3, seeds=4)
    assert config.fingerprint(longer)["digest"] == fp["digest"]
    other = config.RunConfig(name="alternating", members=members, seed=3, seeds=5)
    assert config.difference(config.fingerprint(other), fp).startswith("seeds")


@pytest.mark.parametrize(
    "change,words",
    [
        (lambda d: [], "config.json='list' is of the wrong type; allowed: a JSON object"),
        (lambda d: dict(d, seeds="abc"), "seeds='abc' is of the wrong type; allowed: an integer"),
        (lambda d: dict(d, seed=1.5), "seed=1.5 is of the wrong type; allowed: an integer"),
        (lambda d: {**d, "execution": {**d["execution"], "chunk": "10"}}, "execution.chunk='10'"),
        (
            lambda d: {
                **d,
                "members": [
                    {
                        **d["members"][0],
                        "protocol": {**d["members"][0]["protocol"], "noise": "bogus"},
                    }
                ],
            },
            "protocol.noise='bogus' is unknown; allowed: signal, state",
        ),
        (lambda d: {**d, "members": [{**d["members"][0], "strategy": 5}]}, "strategy=5"),
        (lambda d: dict(d, colour="red"), "colour='red' is not a setting"),
        (  # a continuation names another engine than its own
            lambda d: dict(
                d, continued_from={"engine": "mujoco", "generation": 2, "fingerprint": "0" * 64}
            ),
            "allowed: absent, or {engine: another engine, generation: >= 1, fingerprint: SHA-256}",
        ),
        (
            lambda d: {**d, "members": [{**d["members"][0], "steps": 1e9}]},
            "steps=1000000000.0 is of the wrong type",
        ),
    ],
)
def test_a_bad_config_json_on_resume_is_one_line(tmp_path, capsys, change, words):
    out = tmp_path / "run"
    shutil.copytree(V2 / "run_g2", out)  # a format-2 run: refused before any training
    good = json.loads((out / "config.json").read_text())
    (out / "config.json").write_text(json.dumps(change(good)))
    assert cli("alternating_noisy", "--resume", "--quiet", "--out", out) == 2
    err = capsys.readouterr().err.strip()
    assert words in err and len(err.splitlines()) == 1 and "Traceback" not in err, err


def test_a_saved_run_of_an_optional_strategy_reads_without_its_package(monkeypatch):
    pytest.importorskip("evosax")
    from cpgjax.algorithms import registry

    members = (experiments.config("nominal", "open_es", steps=10, backend="mujoco"),)
    data = json.loads(json.dumps(config.to_json(config.RunConfig(name="nominal", members=members))))
    monkeypatch.setattr(registry.Strategy, "available", lambda self: False)  # no evosax here
    assert config.from_json(data).members[0].settings == members[0].settings
    data["members"][0]["strategy"] = "nope"
    with pytest.raises(fields.ConfigError, match="strategy='nope' is unknown; allowed: ea, pibb"):
        config.from_json(data)


def test_the_backend_is_resolved_once_per_run(tmp_path, monkeypatch):
    calls = []
    resolve = physics.resolve
    monkeypatch.setattr(physics, "resolve", lambda b: calls.append(b) or resolve(b))
    assert cli("nominal", "--generations", 1, "--steps", 5, "--seeds", 1, "--eval-episodes", 1,
               "--quiet", "--out", tmp_path / "r") == 0  # fmt: skip
    assert calls == ["auto"]


def test_the_trainer_imports_no_experiment():
    code = "import sys, cpgjax.trainer; print('cpgjax.experiments' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"


def test_one_rule_per_setting():
    with pytest.raises(
        fields.ConfigError, match=r"^sigma0=inf is out of range; allowed: \[0, 100\]$"
    ):
        from cpgjax.algorithms import pibb

        pibb.PIBBConfig(sigma0=float("inf"))
    e = fields.ConfigError("pop_size", 0, ">= 1")
    assert str(e.renamed("--ea-pop-size")) == "--ea-pop-size=0 is out of range; allowed: >= 1"
    assert config.Protocol(initial_clamp=False).describe() == "initial_clamp False"


def test_authors_code_records_every_switch(tmp_path):
    out = tmp_path / "run"
    assert cli("alternating_noisy", "--protocol", "authors-code", "--selection", "shifted",
               "--generations", 2, "--steps", 15, "--seeds", 1, "--eval-episodes", 1,
               "--quiet", "--backend", "mujoco", "--out", out) == 0  # fmt: skip
    want = dict(fields.to_dict(config.PROTOCOLS["authors-code"]), selection="shifted")
    saved = json.loads((out / "config.json").read_text())
    assert all(m["protocol"] == want for m in saved["members"])
    summary = json.loads((out / "summary.json").read_text())
    assert summary["protocol"] == want
    assert "noise state" in summary["description"]
    assert "selection proportional" not in summary["protocol_text"]
    # the authors' EA re-evaluates its population each generation instead of once at the start
    ea = [r for r in rows(out / "metrics.csv")[1:] if r[1] == "ea"]
    assert [int(r[6]) for r in ea] == [20 * 15, 40 * 15]
