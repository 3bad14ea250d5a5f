import csv
import json
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from cpgjax import run

TINY = [
    "--generations",
    "4",
    "--steps",
    "30",
    "--seeds",
    "2",
    "--chunk",
    "2",
    "--eval-episodes",
    "2",
    "--quiet",
    "--backend",
    "mujoco",
]


def cli(*args):
    return run.main([str(a) for a in args])


def read_csv(path):
    with open(path) as f:
        return list(csv.DictReader(f))


def test_end_to_end_outputs(tmp_path, capsys):
    out = tmp_path / "run"
    assert cli("alternating", *TINY, "--out", out) == 0
    text = capsys.readouterr().out
    assert "figure:" in text and str(out / "reward_curve.png") in text
    for name in [
        "metrics.csv",
        "reward_curve.png",
        "summary.json",
        "config.json",
        "best_params_ea.npz",
        "best_params_pibb.npz",
    ]:
        assert (out / name).stat().st_size > 0, name
    assert (out / "reward_curve.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    rows = read_csv(out / "metrics.csv")
    assert list(rows[0]) == [
        "experiment",
        "algorithm",
        "seed",
        "generation",
        "best",
        "mean",
        "env_steps",
        "wall_seconds",
    ]
    assert len(rows) == 2 * 2 * 4  # algorithms x seeds x generations
    ea_rows = [r for r in rows if r["algorithm"] == "ea" and r["seed"] == "0"]
    assert [int(r["env_steps"]) for r in ea_rows] == [(10 + 20 * g) * 30 for g in range(1, 5)]
    summary = json.loads((out / "summary.json").read_text())
    assert set(summary["algorithms"]) == {"ea", "pibb"}
    ev = summary["algorithms"]["ea"]["evaluation"]
    assert {(r["cpg_set"], r["noise_sigma"]) for r in ev} == {
        (s, n) for s in ("nominal", "medium", "high") for n in (0.0, 0.05)
    }
    p = np.load(out / "best_params_ea.npz")
    assert p["theta"].shape == (2, 160) and p["centres"].shape == (2, 20, 2)
    assert np.load(out / "best_params_pibb.npz")["theta"].shape == (2, 120)
    # final best in the summary is the curve's last rolling-mean value
    best = np.array(
        [
            [float(r["best"]) for r in rows if r["algorithm"] == "ea" and r["seed"] == s]
            for s in ("0", "1")
        ]
    )
    assert summary["algorithms"]["ea"]["final_best_rolling_mean"]["per_seed"] == pytest.approx(
        best.mean(axis=1), rel=1e-5
    )

    # an existing run is never overwritten without --resume or --force
    before = (out / "metrics.csv").read_bytes()
    assert cli("alternating", *TINY, "--out", out) == 2
    assert "already holds a run" in capsys.readouterr().err
    assert (out / "metrics.csv").read_bytes() == before
    # --resume of a finished run reproduces its numbers exactly
    assert cli("alternating", "--resume", "--quiet", "--out", out) == 0
    assert (out / "metrics.csv").read_text().splitlines()[1].split(",")[
        :6
    ] == before.decode().splitlines()[1].split(",")[:6]
    assert [r["best"] for r in read_csv(out / "metrics.csv")] == [r["best"] for r in rows]


@pytest.mark.parametrize(
    "args,msg",
    [
        (
            ["walk"],
            "unknown experiment 'walk'; "
            "allowed: nominal_fixed, nominal, alternating, alternating_noisy",
        ),
        (["nominal", "--seeds", "0"], "--seeds=0 is out of range; allowed: 1..1,000,000"),
        (["nominal", "--generations", "-3"], "--generations=-3 is out of range"),
        (["nominal", "--steps", "0"], "--steps=0 is out of range"),
        (["nominal", "--resume"], "nothing to resume"),
        (
            ["nominal", "--backend", "mujoco", "--mjx-ls-iterations", "5"],
            "--mjx-ls-iterations applies to the mjx backend only; the backend is mujoco",
        ),
        (["nominal", "--backend", "mjx", "--mjx-iterations", "0"], "--mjx-iterations=0 is out"),
        (
            ["nominal", "--backend", "mjx", "--mjx-iterations", "99999999999"],
            "--mjx-iterations=99999999999 is out of range; allowed: 1..10000",
        ),
        (["nominal", "--ea-mutation-sigma", "inf"], "--ea-mutation-sigma=inf is out of range"),
        (["nominal", "--pibb-sigma0", "1e308"], "--pibb-sigma0=1e+308 is out of range"),
        (["nominal", "--pibb-h", "inf"], "--pibb-h=inf is out of range; allowed: [0, 80]"),
        (
            ["nominal", "--algorithm", "open_es", "--open-es-learning-rate", "inf"],
            "--open-es-learning-rate=inf is out of range",
        ),
        (
            ["nominal", "--algorithm", "snes", "--snes-sigma0", "nan"],
            "--snes-sigma0=nan is out of range",
        ),
        (
            ["nominal", "--open-es-population", "4"],
            "--open-es-population sets a setting of open_es, which this run does not train",
        ),
    ],
)
def test_bad_input_one_line_exit_2(tmp_path, capsys, args, msg):
    assert cli(*args, "--out", tmp_path / "x") == 2
    err = capsys.readouterr().err.strip()
    assert msg in err and len(err.splitlines()) == 1 and "Traceback" not in err


def test_contradictory_and_unknown_choice(tmp_path, capsys):
    out = tmp_path / "r"
    out.mkdir()
    (out / "config.json").write_text('{"experiment": "nominal"}')
    assert cli("nominal", "--resume", "--force", "--out", out) == 2
    assert "contradict" in capsys.readouterr().err
    with pytest.raises(SystemExit) as e:  # argparse: exit code 2 for an invalid choice
        cli("nominal", "--backend", "gpu")
    assert e.value.code == 2


def test_force_refuses_a_folder_that_is_not_a_run(tmp_path, capsys):
    (tmp_path / "precious.txt").write_text("keep me")
    assert cli("nominal", *TINY, "--out", tmp_path, "--force") == 2
    assert (tmp_path / "precious.txt").read_text() == "keep me"


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGKILL])
@pytest.mark.slow
def test_interrupt_then_resume_equals_uninterrupted(tmp_path, sig):
    out = tmp_path / "run"
    args = [
        "nominal",
        "--algorithm",
        "ea",
        "--generations",
        "100",
        "--steps",
        "30",
        "--seeds",
        "1",
        "--chunk",
        "5",
        "--checkpoint-every",
        "1",
        "--quiet",
        "--backend",
        "mujoco",
        "--eval-episodes",
        "1",
        "--out",
        str(out),
    ]
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    proc = subprocess.Popen(
        [sys.executable, "-m", "cpgjax.run", *args],
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    deadline = time.time() + 240
    while not (out / "checkpoints").exists() and time.time() < deadline:
        time.sleep(0.05)  # the first chunk is done: compiled and running
    time.sleep(0.3)
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=240)
    if sig == signal.SIGINT:  # Ctrl-C: a checkpoint, a one-line hint, exit code 130
        assert proc.returncode == 130, err[-2000:]
        assert "--resume" in err and "Traceback" not in err
    else:  # kill -9: whatever the last checkpoint was
        assert proc.returncode == -signal.SIGKILL
    assert (out / "checkpoints").exists()
    assert not (out / "summary.json").exists()
    assert run.main([*args[:1], "--resume", "--quiet", "--out", str(out)]) == 0
    rows = read_csv(out / "metrics.csv")
    assert [int(r["generation"]) for r in rows] == list(range(1, 101))
    ref = tmp_path / "ref"
    assert run.main([*args[:-1], str(ref)]) == 0
    assert [r["best"] for r in read_csv(ref / "metrics.csv")] == [r["best"] for r in rows]
    ours, theirs = (np.load(d / "best_params_ea.npz")["theta"] for d in (out, ref))
    np.testing.assert_array_equal(ours, theirs)


@pytest.mark.slow
def test_all_trains_the_grid_together_and_reports(tmp_path, capsys):
    tiny = ["--generations", "2", "--steps", "20", "--seeds", "1", "--eval-episodes", "1"]
    tiny += ["--quiet", "--backend", "mujoco"]
    assert cli("all", *tiny, "--out", tmp_path / "grid") == 0
    assert "8 run(s) trained together" in capsys.readouterr().out
    for name in ("nominal_fixed", "nominal", "alternating", "alternating_noisy"):
        d = tmp_path / "grid" / name
        for f in ("metrics.csv", "summary.json", "config.json", "best_params_ea.npz"):
            assert (d / f).stat().st_size > 0, (name, f)
        assert json.loads((d / "config.json").read_text())["name"] == "all"
    report = tmp_path / "grid" / "report"
    md = (report / "results.md").read_text()
    assert "alternating_noisy" in md and "nominal_fixed" in md
    assert (report / "fig7_alternating_noisy.png").read_bytes()[:4] == b"\x89PNG"
    # the grid's nominal experiment is exactly the nominal experiment run alone
    assert cli("nominal", *tiny, "--out", tmp_path / "alone") == 0
    grid_rows = read_csv(tmp_path / "grid" / "nominal" / "metrics.csv")
    alone_rows = read_csv(tmp_path / "alone" / "metrics.csv")
    assert [r["best"] for r in grid_rows] == [r["best"] for r in alone_rows]
    # a finished grid resumes to the same numbers; an unfinished one is refused a restart
    assert cli("all", "--resume", "--quiet", "--out", tmp_path / "grid") == 0
    assert read_csv(tmp_path / "grid" / "nominal" / "metrics.csv") == grid_rows
    assert cli("all", *tiny, "--out", tmp_path / "grid") == 2
    assert "already holds a run" in capsys.readouterr().err


@pytest.mark.parametrize("module", ["run", "study", "report", "replay", "versions"])
def test_every_programs_help_shows_real_flags_and_defaults(module, capsys):
    import importlib

    main = importlib.import_module(f"cpgjax.{module}").main
    if module == "versions":
        main()
    else:
        with pytest.raises(SystemExit) as e:
            main(["--help"])
        assert e.value.code == 0
    text = capsys.readouterr().out
    assert text.strip()
    for leak in (" object at 0x", "_MISSING_TYPE", "<class ", "<function "):
        assert leak not in text, f"python -m cpgjax.{module} --help: {leak!r} in\n{text}"
