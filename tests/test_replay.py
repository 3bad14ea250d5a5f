import numpy as np
import pytest

from cpgjax import replay, run


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("runs") / "alt"
    args = [
        "alternating_noisy",
        "--generations",
        "3",
        "--steps",
        "60",
        "--seeds",
        "2",
        "--eval-episodes",
        "1",
        "--quiet",
        "--backend",
        "mujoco",
        "--out",
        str(out),
    ]
    assert run.main(args) == 0
    return out


@pytest.mark.parametrize("alg,cpg_set,noise", [("ea", "high", None), ("pibb", "nominal", 0.0)])
def test_gymnasium_return_equals_cpgjax_return(run_dir, alg, cpg_set, noise):
    theta, exp, steps, _ = replay.load_policy(run_dir, alg, 1)
    assert (exp, steps) == ("alternating_noisy", 60)
    r = replay.replay(theta, exp, alg, steps=steps, cpg_set=cpg_set, noise_sigma=noise, key=3)
    assert r.gym_return == pytest.approx(r.cpgjax_return, rel=1e-5, abs=1e-4)
    other = replay.replay(theta, exp, alg, steps=steps, cpg_set=cpg_set, noise_sigma=noise, key=4)
    assert other.gym_return != r.gym_return  # the key matters: another phase and reset


def test_cli_renders_headless(run_dir, tmp_path, capsys):
    gif, strip = tmp_path / "gait.gif", tmp_path / "strip.png"
    code = replay.main([str(run_dir), "--video", str(gif), "--strip", str(strip), "--every", "6"])
    assert code == 0
    text = capsys.readouterr().out
    assert "Gymnasium HalfCheetah-v5 return" in text and "cpgjax return" in text
    assert gif.read_bytes()[:6] == b"GIF89a" and strip.read_bytes()[:4] == b"\x89PNG"
    theta, exp, _, _ = replay.load_policy(run_dir, "ea", 0)
    r = replay.replay(theta, exp, "ea", steps=12, render_every=4)
    assert len(r.frames) == 3 and r.frames[0].shape == (240, 320, 3)
    assert np.asarray(r.frames[0]).std() > 5  # a real picture, not a blank buffer


def test_bad_replay_input(run_dir, tmp_path, capsys):
    assert replay.main([str(tmp_path)]) == 2
    assert "does not exist" in capsys.readouterr().err
    assert replay.main([str(run_dir), "--seed-index", "7"]) == 2
    assert "--seed-index=7 is out of range; allowed: 0..1" in capsys.readouterr().err
    assert replay.main([str(run_dir), "--cpg-set", "fast"]) == 2
    assert "unknown CPG set 'fast'" in capsys.readouterr().err
