"""The run folder's one owner (cpgjax.folders.RunFolder): every committed folder reads
through it, its summary is checked field by field, no other module spells its files, and
a run is finished by one rule.  Nothing here trains."""

import ast
import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest

from cpgjax import folders, io

ROOT = Path(__file__).resolve().parents[1]
COMMITTED = [ROOT / "results", ROOT / "docs" / "results" / "runs", ROOT / "tests" / "data"]


def test_every_committed_run_folder_reads_through_the_owner():
    found = folders.find(COMMITTED)
    assert len(found) >= 10  # the studies, the paper's runs, the two fixtures
    for rf, _ in found:
        run = rf.config()
        m = rf.metrics()
        members = [x for x in run.members if x.experiment == rf.experiment(run)]
        assert sorted(m.best) == sorted(x.strategy for x in members), rf
        for s, best in m.best.items():
            assert best.shape == (run.seeds, m.generations) == m.mean[s].shape, rf
            assert len(m.seeds[s]) == run.seeds and np.all(np.diff(m.env_steps[s]) > 0), rf
        summary = rf.summary()
        gens = max(x.generations for x in members)
        # the one rule: finished once summary.json says the run's generations
        assert rf.finished() == (summary is not None and summary.generations >= gens), rf
        if summary is not None:
            assert sorted(summary.algorithms) == sorted(m.best), rf
            assert rf.generations_done() >= m.generations or not rf.checkpoints.exists()
            for s in summary.algorithms:
                assert rf.policy(s).shape[0] == run.seeds, rf
        else:
            assert rf.generations_done() == m.generations, rf  # metrics kept at checkpoints


def _a_summary(tmp_path) -> tuple[folders.RunFolder, dict]:
    """A copy of the v2 fixture's folder, and its summary.json as a dict."""
    import shutil

    src = ROOT / "tests" / "data" / "v2" / "run_g2"
    shutil.copytree(src, tmp_path / "run")
    rf = folders.RunFolder(tmp_path / "run")
    return rf, json.loads(rf.summary_file.read_text())


def test_a_summary_round_trips_and_keeps_unknown_keys_out(tmp_path):
    rf, raw = _a_summary(tmp_path)
    s = rf.summary()
    assert folders.Summary.from_json(s.to_json(), "x") == s
    assert s.generations == raw["generations"] and s.device == raw["device"]
    rf.write_summary(s)  # rewritten by the owner: read back equal, its keys in their order
    assert rf.summary() == s
    keys = list(json.loads(rf.summary_file.read_text()))
    assert keys == [k for k in folders._SUMMARY_ORDER if k in keys]
    assert {k: raw[k] for k in raw if k in keys} == {
        k: v for k, v in json.loads(rf.summary_file.read_text()).items() if k in raw
    }
    raw["written_by_a_newer_cpgjax"] = 1  # a later format's key: read, left out
    rf.summary_file.write_text(json.dumps(raw))
    assert rf.summary() == s


@pytest.mark.parametrize(
    "change,words",
    [
        (lambda d: d.update(generations="500"), "generations='500' is not int"),
        (lambda d: d.pop("device"), "lacks 'device'"),
        (lambda d: d.update(seeds=None), "seeds=None is not list"),
        (lambda d: d["algorithms"]["ea"].update(wall_seconds="x"), "algorithms.ea: wall_seconds"),
        (
            lambda d: d["algorithms"]["ea"]["evaluation"][0].update(mean_return="1"),
            "algorithms.ea.evaluation mean_return='1' is not valid",
        ),  # fmt: skip
        (lambda d: d.update(algorithms=[]), "'algorithms' is not an object"),
    ],
)
def test_a_bad_summary_is_one_line_naming_the_field(tmp_path, change, words):
    rf, raw = _a_summary(tmp_path)
    change(raw)
    rf.summary_file.write_text(json.dumps(raw))
    with pytest.raises(io.BadFile) as e:
        rf.summary()
    assert words in str(e.value) and "\n" not in str(e.value)
    assert rf.finished_generations() is None and not rf.finished()  # damaged: not finished


def test_metrics_read_back_what_was_written(tmp_path):
    from cpgjax import outputs

    rf, _ = _a_summary(tmp_path)
    member = rf.config().members[0]
    best = np.array([[1.5, 2.25, 3.0], [0.5, 0.75, 4.0]])
    curve = outputs.Curve(member, [3, 7], best, best - 1, np.array([1.0, 2.0, 3.5]),
                          np.array([10, 20, 30]))  # fmt: skip
    rf.write_metrics([curve])
    m = rf.metrics()
    np.testing.assert_array_equal(m.best[member.strategy], best)
    np.testing.assert_array_equal(m.mean[member.strategy], best - 1)
    np.testing.assert_array_equal(m.env_steps[member.strategy], [10, 20, 30])
    assert m.seeds[member.strategy] == [3, 7] and m.generations == 3
    text = rf.metrics_file.read_text().splitlines()
    assert text[0] == ",".join(folders.METRICS)
    rf.metrics_file.write_text("\n".join([*text, text[-1]]) + "\n")  # a generation twice
    with pytest.raises(io.BadFile, match="generation 3 appears twice"):
        rf.metrics()


def test_no_other_module_spells_a_run_folders_files():
    """The file names of a run folder are code in cpgjax.folders only (docstrings and
    messages may name them; a literal used as a path may not)."""
    names = {"config.json", "metrics.csv", "summary.json", "checkpoints"}
    offenders = []
    for path in sorted((ROOT / "cpgjax").rglob("*.py")):
        if path.name == "folders.py":
            continue
        tree = ast.parse(path.read_text())
        for node in ast.walk(tree):
            # a path literal: joined with "/" (folder / "metrics.csv") or a glob pattern
            if isinstance(node, ast.BinOp) and isinstance(node.op, ast.Div):
                for side in (node.left, node.right):
                    if isinstance(side, ast.Constant) and side.value in names:
                        offenders.append(f"{path.name}:{node.lineno} {side.value}")
            if isinstance(node, ast.Constant) and isinstance(node.value, str):
                if node.value.startswith("best_params_") or node.value in {
                    "experiment,algorithm,seed,generation",
                    "wall_seconds",
                }:
                    offenders.append(f"{path.name}:{node.lineno} {node.value}")
    assert not offenders, offenders


def test_the_evaluation_memory_bound_is_per_member():
    """The final evaluation runs one member at a time: ``all`` (8 members) may take as many
    --eval-episodes as nominal (2) before the memory check refuses."""
    from cpgjax import cli, run

    def most(experiment: str) -> int:
        flags = ["--seeds", "1", "--steps", "20000", "--eval-episodes", "100000"]
        args = run.build_parser().parse_args([experiment, *flags])
        config = cli.build(experiment, args.algorithm, cli.given(args), args.protocol)
        with pytest.raises(io.UsageError) as e:
            run._check_memory(config)
        text = str(e.value)
        return int(text.split("allowed: --eval-episodes <= ")[1].split()[0].replace(",", ""))

    assert most("all") == most("nominal") > 0


def test_a_setting_added_later_keeps_the_committed_fingerprints():
    """A protocol switch added later (``added=True``), at its default, leaves the fingerprint
    of a committed run's checkpoint as it was (the run resumes); set, it changes it."""
    from cpgjax import checkpoints, fields
    from cpgjax import config as config_lib

    rf = folders.RunFolder(ROOT / "results" / "paper" / "mujoco" / "nominal")
    run = rf.config()
    step = checkpoints.steps(rf.checkpoints)[0]
    recorded = checkpoints.read_meta(rf.checkpoints, step)["fingerprint"]["digest"]
    assert config_lib.fingerprint(run)["digest"] == recorded

    @dataclasses.dataclass(frozen=True)
    class Later(config_lib.Protocol):
        new_switch: str = fields.setting(
            "old", "a switch added later", choices=("old", "new"), added=True
        )

    def digest(value: str) -> str:
        members = tuple(
            dataclasses.replace(m, protocol=Later(**fields.to_dict(m.protocol), new_switch=value))
            for m in run.members
        )
        return config_lib.fingerprint(dataclasses.replace(run, members=members))["digest"]

    assert digest("old") == recorded
    assert digest("new") != recorded


def test_a_bare_member_claims_no_experiment_it_is_not():
    """TrainConfig() has nominal sets and no noise: it is not labelled as one of the
    paper's experiments (it was labelled alternating_noisy)."""
    from cpgjax import experiments
    from cpgjax.config import TrainConfig

    bare = TrainConfig()
    for name in experiments.PAPER:
        made = experiments.config(name, bare.strategy)
        if bare.experiment == name:
            assert (bare.cpg_sets, bare.noise_sigma) == (made.cpg_sets, made.noise_sigma)
    assert bare.experiment not in experiments.PAPER
