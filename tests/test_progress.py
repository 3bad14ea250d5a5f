"""Progress callbacks: metrics.csv at every checkpoint, TensorBoard scalars, the console bar."""

import dataclasses
import json
import struct

import numpy as np
import pytest

from cpgjax import experiments, outputs, progress, runner
from cpgjax.config import Execution


def events(path):
    """The scalar values of a TensorBoard event file, ``{tag: [(step, value)]}``."""
    from tensorboardX.proto import event_pb2

    data, out, i = path.read_bytes(), {}, 0
    while i < len(data):  # records: length (8), its crc (4), the event, its crc (4)
        (n,) = struct.unpack("<Q", data[i : i + 8])
        e = event_pb2.Event.FromString(data[i + 12 : i + 12 + n])
        for v in e.summary.value:
            out.setdefault(v.tag, []).append((e.step, v.simple_value))
        i += 16 + n
    return out


def test_tensorboard_and_csv_follow_the_training(tmp_path):
    members = [
        experiments.config("nominal", s, generations=3, steps=10, backend="mujoco")
        for s in ("ea", "pibb")
    ]
    seen = []
    fns = progress.combine(
        seen.append,
        progress.metrics_csv([{"nominal": tmp_path / "run"}]),
        progress.tensorboard(tmp_path / "tb"),
        progress.console(enabled=False),
    )
    ex = Execution(chunk=1, checkpoint_every=2)
    results = runner.run_group(members, [4, 5], tmp_path / "ck", execution=ex, progress_fn=fns)
    kinds = [e.kind for e in seen]
    assert kinds[0] == "start" and kinds[-1] == "end" and kinds.count("chunk") == 3
    assert kinds.count("checkpoint") == 2  # after chunk 2 and at the end
    rows = (tmp_path / "run" / "metrics.csv").read_text().splitlines()
    assert len(rows) == 1 + 2 * 2 * 3
    (ea_file,) = (tmp_path / "tb" / "nominal-ea").iterdir()
    scalars = events(ea_file)
    best = scalars["best/seed_5"]
    assert [s for s, _ in best] == [1, 2, 3]
    np.testing.assert_allclose([v for _, v in best], results[0].best[1], rtol=1e-6)
    assert set(scalars) == {"best/seed_4", "best/seed_5", "mean/seed_4", "mean/seed_5",
                            "env_steps_per_second"}  # fmt: skip


def test_metrics_written_during_training_are_the_finished_runs(tmp_path):
    member = experiments.config("nominal", "pibb", generations=2, steps=10, backend="mujoco")
    r = runner.run(member, [0], tmp_path / "ck")
    outputs.write_metrics(tmp_path / "a", [r])
    csv = progress.metrics_csv([{"nominal": tmp_path / "b"}])
    runner.run(member, [0], tmp_path / "ck2", progress_fn=csv)
    a, b = ((tmp_path / d / "metrics.csv").read_text().splitlines() for d in "ab")
    assert [r.split(",")[:7] for r in a] == [r.split(",")[:7] for r in b]


def test_the_bar_says_it_compiles_before_the_first_chunk(capsys):
    """While the first chunk compiles, the bar says so, and for how many worlds (every
    member's episodes per generation, every seed)."""
    members = tuple(experiments.config("nominal", s, steps=10) for s in ("ea", "pibb"))
    empty = np.zeros((2, 2, 0))
    start = runner.Event("start", 0, 6, members, [0, 1], empty, empty, np.zeros(0))
    bar = progress.console()
    bar(start)
    bar(runner.Event("end", 0, 6, members, [0, 1], empty, empty, np.zeros(0)))
    err = capsys.readouterr().err
    worlds = progress.worlds(start)
    assert f"compiling the program for {worlds:,} worlds" in err
    from cpgjax import trainer

    assert worlds == 2 * sum(trainer.build_algorithm(m).evaluations_per_step for m in members)


def test_the_bar_estimates_the_compile_from_the_last_one_and_the_time_left(
    capsys, tmp_path, monkeypatch
):
    """The first program on a host says only that it compiles; its time to the first chunk
    is remembered per member structure, and the next program's bar gives it as an estimate.
    The time left is the generations left at the bar's rate plus the final evaluation's env
    steps at the training's env steps a second."""
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    members = tuple(experiments.config("nominal", s, steps=10) for s in ("ea", "pibb"))
    empty = np.zeros((2, 2, 0))
    start = runner.Event("start", 0, 6, members, [0, 1], empty, empty, np.zeros(0))
    chunk = runner.Event("chunk", 2, 6, members, [0, 1], np.ones((2, 2, 1)), np.ones((2, 2, 1)),
                         np.zeros(2), rate=1000.0)  # fmt: skip
    end = runner.Event("end", 6, 6, members, [0, 1], empty, empty, np.zeros(0))
    first = progress.console()
    first(start)
    assert ", about" not in capsys.readouterr().err  # nothing compiled here yet
    assert progress.compile_estimate(start) is None
    first(chunk)
    assert "left with the final evaluation" not in capsys.readouterr().err  # compile's rate
    first(dataclasses.replace(chunk, done=4))
    first(end)
    err = capsys.readouterr().err
    assert "left with the final evaluation" in err
    per = json.loads((tmp_path / "cpgjax" / progress.COMPILES_FILE).read_text())
    per = per[f"{members[0].backend} {members[0].body} per structure"]
    assert per > 0 and progress.compile_estimate(start) == pytest.approx(2 * per)
    again = progress.console()
    again(start)
    again(end)
    assert f"worlds, about {2 * per:.0f} s (the first chunk" in capsys.readouterr().err
    # 2 members x 2 seeds x 3 CPG sets x 5 episodes x 2 noise levels x 10 steps = 1,200
    left = progress.seconds_left(chunk, {"rate": 0.5, "n": 2, "elapsed": 4.0}, 5)
    assert left == pytest.approx(4 / 0.5 + 1200 / 1000)
    assert progress.seconds_left(chunk, {"rate": None, "n": 0, "elapsed": 0.0}, 5) is None
