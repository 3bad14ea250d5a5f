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
    theta, member = replay.load_policy(run_dir, alg, 1)
    assert (member.experiment, member.steps, member.strategy) == ("alternating_noisy", 60, alg)
    r = replay.replay(theta, member, cpg_set=cpg_set, noise_sigma=noise, key=3)
    assert r.gym_return == pytest.approx(r.cpgjax_return, rel=1e-5, abs=1e-4)
    other = replay.replay(theta, member, cpg_set=cpg_set, noise_sigma=noise, key=4)
    assert other.gym_return != r.gym_return  # the key matters: another phase and reset


def test_cli_renders_headless(run_dir, tmp_path, capsys):
    gif, strip = tmp_path / "gait.gif", tmp_path / "strip.png"
    code = replay.main([str(run_dir), "--video", str(gif), "--strip", str(strip), "--every", "6"])
    assert code == 0
    text = capsys.readouterr().out
    assert "Gymnasium HalfCheetah-v5 return" in text and "cpgjax return" in text
    assert gif.read_bytes()[:6] == b"GIF89a" and strip.read_bytes()[:4] == b"\x89PNG"
    theta, member = replay.load_policy(run_dir, "ea", 0)
    r = replay.replay(theta, member, steps=12, render_every=4)
    assert len(r.frames) == 3 and r.frames[0].shape == (240, 320, 3)
    assert np.asarray(r.frames[0]).std() > 5  # a real picture, not a blank buffer


@pytest.mark.slow
def test_the_command_picks_an_offscreen_platform_itself(run_dir, tmp_path):
    """No display and no MUJOCO_GL (a new user's shell): the command picks EGL or OSMesa
    before anything imports mujoco, and renders."""
    import os
    import subprocess
    import sys

    env = {k: v for k, v in os.environ.items() if k not in ("MUJOCO_GL", "DISPLAY",
                                                             "PYOPENGL_PLATFORM")}  # fmt: skip
    strip = tmp_path / "strip.png"
    cmd = [sys.executable, "-m", "cpgjax.replay", str(run_dir), "--strip", str(strip),
           "--steps", "12", "--every", "6"]  # fmt: skip
    done = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr[-2000:]
    assert strip.read_bytes()[:4] == b"\x89PNG"


def test_bad_replay_input(run_dir, tmp_path, capsys):
    assert replay.main([str(tmp_path)]) == 2
    assert "does not exist" in capsys.readouterr().err
    assert replay.main([str(run_dir), "--seed-index", "7"]) == 2
    assert "--seed-index=7 is out of range; allowed: 0..1" in capsys.readouterr().err
    assert replay.main([str(run_dir), "--cpg-set", "fast"]) == 2
    assert "--cpg-set='fast' is unknown; allowed: nominal, medium, high" in capsys.readouterr().err


@pytest.mark.parametrize(
    "args,words",
    [
        (["--key", "-1"], "--key=-1 is out of range; allowed: 0..2**32 - 1"),
        (["--key", str(2**64)], "--key=18446744073709551616 is out of range"),
        (["--steps", str(10**9)], "--steps=1000000000 is out of range; allowed: 1..1,000,000"),
        (["--every", "0"], "--every=0 is out of range"),
        (["--video", "v.avi"], "video v.avi has suffix '.avi'; allowed: .gif, .mp4"),
        (["--video", "/proc/nope/v.gif"], "cannot write /proc/nope/v.gif"),
    ],
)
def test_bad_replay_options_before_any_work(run_dir, capsys, args, words):
    assert replay.main([str(run_dir), *args]) == 2
    err = capsys.readouterr().err.strip()
    assert words in err and len(err.splitlines()) == 1, err


@pytest.mark.parametrize(
    "content,words",
    [
        ("[]", "is of the wrong type; allowed: a JSON object"),
        ('{"format": 2}', "members"),
        ('{"experiment": "nominal"}', "format=None is missing"),
    ],
)
def test_replay_on_a_bad_config(run_dir, tmp_path, capsys, content, words):
    import shutil

    d = tmp_path / "copy"
    shutil.copytree(run_dir, d)
    (d / "config.json").write_text(content)
    assert replay.main([str(d)]) == 2
    err = capsys.readouterr().err.strip()
    assert words in err and len(err.splitlines()) == 1, err


def test_replay_without_opengl_is_one_line(run_dir, tmp_path, capsys, monkeypatch):
    import mujoco

    def no_gl(*a, **k):
        raise mujoco.FatalError("gladLoadGL error")

    monkeypatch.setattr(mujoco, "Renderer", no_gl)
    assert replay.main([str(run_dir), "--strip", str(tmp_path / "s.png"), "--steps", "6"]) == 2
    err = capsys.readouterr().err.strip()
    assert "cannot render" in err and len(err.splitlines()) == 1, err


def test_replay_velocity_uses_the_bodys_own_time_step():
    from cpgjax import experiments, morphologies

    member = experiments.config("walker2d_nominal", steps=5, backend="mujoco")
    theta = np.zeros(member.eval_config.network.n_outputs * 20 + 40, np.float32)
    r = replay.replay(theta, member)
    assert r.dt == morphologies.WALKER2D.dt != morphologies.HALF_CHEETAH.dt
