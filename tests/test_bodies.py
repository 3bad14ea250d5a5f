"""Body files (cpgjax.bodyfile, docs/bodies.md): the built-in bodies as body files are
today's, the example robots train on both CPU engines alike, a body file no one in the
project wrote trains, replays and refuses a resume once its model changed, and each bad
body file is one line.  Short episodes, tiny populations, one compile per engine."""

import json
import shutil
from pathlib import Path

import jax
import numpy as np
import pytest

from cpgjax import bodyfile, experiments, morphologies, physics, replay, run, trainer
from cpgjax.algorithms.ea import EAConfig

ROBOTS = Path(bodyfile.__file__).parent / "robots"
TINY = ["--seeds", "1", "--generations", "2", "--steps", "30", "--chunk", "1",
        "--eval-episodes", "1", "--algorithm", "ea", "--ea-pop-size", "4",
        "--ea-n-children", "4", "--quiet"]  # fmt: skip

BUILTIN = {
    "half_cheetah": """
        model = "{asset}half_cheetah.xml"
        name = "half_cheetah"
        gym_id = "HalfCheetah-v5"
        [reward]
        ctrl_cost = 0.1
        [gait]
        delayed = ["fthigh", "fshin", "ffoot"]
    """,
    "ant": """
        model = "{asset}ant.xml"
        name = "ant"
        gym_id = "Ant-v5"
        [forward]
        body = "torso"
        [reward]
        ctrl_cost = 0.5
        healthy = 1.0
        contact_cost = 5e-4
        [healthy]
        bounds = [{{ qpos = 2, low = 0.2, high = 1.0, inclusive = true }}]
        finite = true
        terminate = true
        [gait]
        delayed = ["#0", "#1", "#4", "#5"]
    """,
    "walker2d": """
        model = "{asset}walker2d_v5.xml"
        name = "walker2d"
        gym_id = "Walker2d-v5"
        frame_skip = 4
        reset_noise = 5e-3
        reset_qvel = "uniform"
        [reward]
        ctrl_cost = 1e-3
        healthy = 1.0
        [healthy]
        bounds = [{{ joint = "rootz", low = 0.8, high = 2.0 }},
                  {{ joint = "rooty", low = -1.0, high = 1.0 }}]
        terminate = true
    """,  # the gait left out: the proposed one is Walker2d's
}


@pytest.mark.parametrize("name", list(BUILTIN))
def test_builtin_bodies_as_body_files_are_todays(tmp_path, name):
    path = tmp_path / f"{name}.toml"
    path.write_text(BUILTIN[name].format(asset=morphologies.asset("")))
    builtin = morphologies.get(name)
    loaded = morphologies.get(str(path))
    assert loaded == builtin
    acts = np.tanh(np.sin(0.3 * np.arange(10)[:, None] + np.arange(builtin.sizes[2])))[None]
    qp, qv = physics.reset_state(jax.random.key(0), builtin)
    returns = [physics.episode_return(acts.astype(np.float32), qp[None], qv[None], morph=m)
               for m in (builtin, loaded)]  # fmt: skip
    np.testing.assert_array_equal(*returns)
    # the proposed gait is each built-in body's own (Ant's trot, the others' legs alternate)
    assert bodyfile.propose_gait(builtin.model())[0] == builtin.delayed_outputs


def test_a_bare_mjcf_is_a_body_of_defaults():
    morph = morphologies.get(str(ROBOTS / "quadruped.xml"))
    assert (morph.name, morph.frame_skip, morph.ctrl_cost_weight, morph.x_index) == (
        "quadruped", 5, 0.1, 0)  # fmt: skip
    assert morph.x_body is None and not morph.terminate_when_unhealthy and not morph.per_step
    assert morph.delayed_outputs == (2, 3, 4, 5)  # the proposed trot: fr and bl legs


def _one_line_error(capsys, *argv) -> str:
    assert run.main([str(a) for a in argv]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "Traceback" not in err, err
    return err


QUAD = ROBOTS / "quadruped.xml"
NO_ACTUATORS = "<mujoco><worldbody><body><freejoint/><geom size='.1'/></body></worldbody></mujoco>"
NO_CTRLRANGE = NO_ACTUATORS.replace(
    "<freejoint/>", "<freejoint/><body><joint name='j'/><geom size='.1'/></body>"
).replace("</worldbody>", "</worldbody><actuator><motor joint='j'/></actuator>")


@pytest.mark.parametrize(
    "toml, xml, words",
    [
        (None, None, "does not exist"),
        ("model = ", None, "not valid TOML"),
        (f'model = "{QUAD}"\nframe_skp = 5', None, "frame_skp=5 is not a setting; allowed: model"),
        (f'model = "{QUAD}"\n[reward]\nctrl_cost = -1', None, "reward.ctrl_cost=-1.0 is out"),
        ('model = "missing.xml"', None, "does not exist; allowed: the MJCF's path"),
        ('model = "m.xml"', NO_ACTUATORS, "has no actuators; add an <actuator>"),
        ('model = "m.xml"', NO_CTRLRANGE, "have no ctrlrange; add ctrlrange="),
        (f'model = "{QUAD}"\n[forward]\nbody = "torsoo"', None,
         "forward.body='torsoo' is not a body of the model; allowed: world, torso"),
        (f'model = "{QUAD}"\n[gait]\ndelayed = ["hip"]', None,
         "gait.delayed='hip' is not an actuator of the model; allowed: fl_hip"),
        (f'model = "{QUAD}"', None, "backend 'mjx' cannot simulate robot"),
    ],
)  # fmt: skip
def test_a_bad_body_file_is_one_line_naming_it(tmp_path, capsys, toml, xml, words):
    path = tmp_path / "robot.toml"
    if toml is not None:
        path.write_text(toml)
    if xml is not None:
        (tmp_path / "m.xml").write_text(xml)
    backend = "mjx" if "mjx" in words else "mujoco"
    err = _one_line_error(capsys, "nominal", "--body", path, *TINY, "--backend", backend,
                          "--out", tmp_path / "out")  # fmt: skip
    assert words in err and "robot" in err, err
    assert not (tmp_path / "out").exists()  # refused before anything is written


@pytest.fixture(scope="module")
def other(tmp_path_factory):
    """A body file the project did not write (the biped, renamed), trained from the command
    line on the C engine and on MuJoCo Warp on a CPU."""
    pytest.importorskip("cpgjax.physics.warp", reason="warp-lang is not installed")
    root = tmp_path_factory.mktemp("bodies")
    shutil.copy(ROBOTS / "biped.xml", root / "other.xml")
    toml = (ROBOTS / "biped.toml").read_text().replace('"biped.xml"', '"other.xml"')
    (root / "OTHER.toml").write_text(toml)
    outs = {}
    for backend in ("mujoco", "warp"):
        outs[backend] = root / backend
        argv = ["nominal", "--body", root / "OTHER.toml", *TINY, "--backend", backend,
                "--out", outs[backend]]  # fmt: skip
        assert run.main([str(a) for a in argv]) == 0
    return root, outs


@pytest.mark.slow
def test_a_body_file_trains_on_both_engines_alike_and_replays(other, capsys):
    root, outs = other
    best = {}
    for backend, out in outs.items():
        member = json.loads((out / "config.json").read_text())["members"][0]
        assert member["body"] == str(root / "OTHER.toml") and len(member["body_digest"]) == 64
        best[backend] = np.loadtxt(out / "metrics.csv", delimiter=",", skiprows=1,
                                   usecols=4)  # fmt: skip
    np.testing.assert_allclose(best["warp"], best["mujoco"], rtol=1e-3, atol=1e-2)
    capsys.readouterr()
    assert replay.main([str(outs["mujoco"]), "--steps", "30"]) == 0
    lines = capsys.readouterr().out.splitlines()
    mj, ours = (float(x.split("return: ")[1].split()[0]) for x in lines[1:3])
    assert lines[1].startswith("  MuJoCo (mj_step) return") and mj == pytest.approx(ours, 1e-6)


@pytest.mark.slow
def test_a_resume_on_a_changed_model_is_refused(other, capsys):
    root, outs = other
    xml = root / "other.xml"
    original = xml.read_text()
    try:
        xml.write_text(original.replace('gear="8"', 'gear="9"'))
        err = _one_line_error(capsys, "nominal", "--resume", "--generations", "3", "--out",
                              outs["mujoco"])  # fmt: skip
        assert "changed since this run was made" in err and "OTHER.toml" in err, err
    finally:
        xml.write_text(original)


@pytest.mark.slow
def test_the_quadruped_trains_on_both_engines_alike():
    pytest.importorskip("cpgjax.physics.warp", reason="warp-lang is not installed")
    body = str(ROBOTS / "quadruped.toml")
    best = []
    for backend in ("mujoco", "warp"):
        cfg = experiments.config("nominal", "ea", settings=EAConfig(pop_size=4, n_children=4),
                                 generations=2, steps=30, backend=backend, body=body)  # fmt: skip
        assert cfg.eval_config.network.delayed_outputs == (2, 3, 4, 5)  # the proposed trot
        best.append(np.asarray(trainer.make_train(cfg).train([0])[1].best))
    np.testing.assert_allclose(best[1], best[0], rtol=1e-3, atol=1e-2)
