"""Replay a trained policy in the real client: Gymnasium's own environment of its body.

The run's configuration names the body (``HalfCheetah-v5``, ``Ant-v5`` or
``Walker2d-v5``) and the protocol of its evaluation.  A body file's model (docs/bodies.md)
without a Gymnasium environment is stepped with ``mujoco.mj_step`` itself, as such an
environment would step it (:func:`step_rewards`).

``python -m cpgjax.replay RUN_DIR`` loads a run's best policy, builds one episode's
actions and initial state exactly as training does (same key: same warm-up, noise and
reset), steps Gymnasium's environment with ``env.step`` and prints the return Gymnasium
reports next to the one cpgjax computed.  ``--video [PATH]`` (a .gif or .mp4; default
``RUN_DIR/gait_<strategy>.gif``) and ``--strip [PATH]`` render the gait offscreen; on a
machine without a display an offscreen OpenGL platform is picked by itself (EGL, else
OSMesa; ``MUJOCO_GL`` overrides it).
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import sys
from pathlib import Path

import numpy as np

from cpgjax import interrupts

VIDEO_SUFFIXES = (".gif", ".mp4")
MAX_KEY = 2**32 - 1


def _options():
    """The replay's own settings node (a :class:`cpgjax.fields.Checked` dataclass): its
    flags, defaults and ranges come from it, as every program's come from the tree."""
    from cpgjax import config, cpg, fields
    from cpgjax.fields import setting

    @dataclasses.dataclass(frozen=True)
    class Replay(fields.Checked):
        """What to replay of a finished run, and how to render it."""

        seed_index: int = setting(0, "which seed's policy", low=0, high=1_000_000)
        cpg_set: str = setting("nominal", "the CPG parameter set", choices=cpg.SET_NAMES)
        noise_sigma: float | None = setting(None, "CPG noise std", low=0.0, high=10.0)
        key: int = setting(0, "episode randomness", low=0, high=MAX_KEY)
        steps: int | None = setting(None, "episode length", low=1, high=config.MAX_STEPS)
        every: int = setting(3, "render every N steps", low=1, high=1_000_000)

    return Replay


@dataclasses.dataclass
class Replay:
    gym_return: float
    cpgjax_return: float
    frames: list  # RGB arrays, when rendering was asked for
    distance: float  # forward displacement in metres (Gymnasium)
    steps: int = 0  # steps Gymnasium ran before it terminated the episode (or all)
    gym_id: str = ""
    dt: float = 0.05  # seconds per environment step of the body


def headless_gl() -> str | None:
    """Pick an offscreen OpenGL platform for MuJoCo when there is no display and none was
    chosen (``MUJOCO_GL``): EGL where its library loads, else OSMesa.  Returns the choice."""
    if os.environ.get("MUJOCO_GL") or os.environ.get("DISPLAY") or sys.platform == "darwin":
        return os.environ.get("MUJOCO_GL")
    import ctypes.util

    for name, lib in (("egl", "EGL"), ("osmesa", "OSMesa")):
        if ctypes.util.find_library(lib):
            os.environ["MUJOCO_GL"] = name
            os.environ.setdefault("PYOPENGL_PLATFORM", name)
            return name
    return None


def load_policy(run_dir: Path, strategy: str, seed_index: int):
    """``(theta [D], member)`` of a run's best policy; ``member``: its :class:`TrainConfig`."""
    from cpgjax import fields, folders

    rf = folders.RunFolder(run_dir)
    for p in (rf.config_file, rf.params_file(strategy)):
        if not p.exists():
            raise ValueError(f"{p} does not exist; expected a finished cpgjax run folder")
    config = rf.config()
    experiment = rf.experiment(config)
    member = next(
        (m for m in config.members if m.strategy == strategy and m.experiment == experiment),
        None,
    )
    if member is None:
        raise ValueError(
            f"{run_dir} holds no {strategy} run; it trains {', '.join(config.strategies)}"
        )
    thetas = rf.policy(strategy)
    fields.check_range("--seed-index", seed_index, low=0, high=len(thetas) - 1)
    return thetas[seed_index], member


def replay(
    theta: np.ndarray,
    member,
    *,
    cpg_set: str = "nominal",
    noise_sigma: float | None = None,
    key: int = 0,
    render_every: int = 0,
    size: tuple[int, int] = (240, 320),
    steps: int | None = None,
    started=None,
) -> Replay:
    """Drive the body's Gymnasium environment with the policy; compare with cpgjax's return.

    ``member`` is the run's :class:`~cpgjax.config.TrainConfig`; the episode is one of its
    evaluations on ``cpg_set`` (``noise_sigma``: the run's unless given; ``steps`` too).
    ``started()`` is called when everything is set up and the stepping begins.
    """
    started = started or (lambda: None)
    import gymnasium as gym
    import jax
    import jax.numpy as jnp

    from cpgjax import cpg, evaluate, physics

    if cpg_set not in cpg.SET_NAMES:
        raise ValueError(f"unknown CPG set {cpg_set!r}; allowed: {', '.join(cpg.SET_NAMES)}")
    ec = dataclasses.replace(
        member.eval_config,
        backend="mujoco",
        cpg_sets=cpg.SET_NAMES,
        noise_sigma=member.noise_sigma if noise_sigma is None else noise_sigma,
        steps=member.steps if steps is None else steps,
    )
    theta = jnp.asarray(theta, jnp.float32)[None]
    ep = evaluate.episodes(
        ec, theta, jax.random.key(key), jnp.array([cpg.SET_NAMES.index(cpg_set)])
    )
    jax.block_until_ready(ep.actions)
    interrupts.check()  # a long episode: each phase takes a while
    morph = ec.morph
    ours = float(
        physics.episode_return(ep.actions, ep.qpos0, ep.qvel0, morph=morph, backend="mujoco")[0]
    )
    interrupts.check()
    if not morph.gym_id:  # a body file's model: MuJoCo itself is the client
        return _replay_mujoco(morph, ep, ours, render_every, size, started)
    with physics.captured_warnings():  # gymnasium compiles the same XML: same deprecation note
        env = gym.make(morph.gym_id)
    env.reset(seed=key)
    env.unwrapped.set_state(
        np.asarray(ep.qpos0[0], np.float64), np.asarray(ep.qvel0[0], np.float64)
    )
    x0 = float(env.unwrapped.data.qpos[0])
    renderer = camera = None
    frames = []
    if render_every:
        renderer, camera = _renderer(env.unwrapped.model, size)
    started()
    total, survived = 0.0, 0
    try:
        for t, a in enumerate(np.asarray(ep.actions[0])):
            _, r, terminated, _, _ = env.step(a)
            total += float(r)
            survived += 1
            if renderer is not None and t % render_every == 0:
                renderer.update_scene(env.unwrapped.data, camera=camera)
                frames.append(renderer.render().copy())
            if terminated:
                break
            interrupts.check()
        distance = float(env.unwrapped.data.qpos[0]) - x0
    finally:
        if renderer is not None:
            renderer.close()
        env.close()
    return Replay(total, ours, frames, distance, survived, morph.gym_id, morph.dt)


def step_rewards(morph, qpos0, qvel0, actions, render=None):
    """``(per-step rewards, forward displacement)`` of one open-loop episode stepped with
    ``mujoco.mj_step`` as a Gymnasium environment of ``morph`` steps it (x before and after
    each step, the healthy reward and termination after it, the contact cost from
    ``cfrc_ext``); ``render(data)`` is called after every step.  For bodies without a
    Gymnasium environment (body files): the check of the batched engines' return."""
    import mujoco

    m = morph.model()
    d = mujoco.MjData(m)
    d.qpos[:], d.qvel[:] = qpos0, qvel0
    mujoco.mj_forward(m, d)

    def x() -> float:
        return float(d.qpos[morph.x_index] if morph.x_body is None
                     else d.xpos[morph.x_body, morph.x_index])  # fmt: skip

    x0, rewards = x(), []
    for a in np.asarray(actions, np.float64):
        before = x()
        d.ctrl[:] = a
        mujoco.mj_step(m, d, nstep=morph.frame_skip)
        r = morph.forward_reward_weight * (x() - before) / morph.dt
        r -= morph.ctrl_cost_weight * float(np.sum(a**2))
        healthy = bool(morph.healthy(d.qpos[None], d.qvel[None], np)[0])
        if morph.healthy_reward and healthy:
            r += morph.healthy_reward
        if morph.contact_cost_weight:
            mujoco.mj_rnePostConstraint(m, d)
            r -= morph.contact_cost_weight * float(morph.contact_term(d.cfrc_ext, np))
        rewards.append(r)
        if render is not None:
            render(d)
        if morph.terminate_when_unhealthy and not healthy:
            break
        interrupts.check()
    return rewards, x() - x0


def _replay_mujoco(morph, ep, ours: float, render_every: int, size, started) -> Replay:
    """:func:`replay` for a body without a Gymnasium environment: :func:`step_rewards`."""
    frames: list = []
    renderer = camera = None
    if render_every:
        renderer, camera = _renderer(morph.model(), size)
    started()
    step = iter(range(10**12))

    def render(d):
        if renderer is not None and next(step) % render_every == 0:
            renderer.update_scene(d, camera=camera)
            frames.append(renderer.render().copy())

    try:
        rewards, distance = step_rewards(
            morph, np.asarray(ep.qpos0[0], np.float64), np.asarray(ep.qvel0[0], np.float64),
            np.asarray(ep.actions[0]), render,
        )  # fmt: skip
    finally:
        if renderer is not None:
            renderer.close()
    return Replay(float(np.sum(rewards)), ours, frames, distance, len(rewards), "", morph.dt)


def _renderer(model, size):
    """An offscreen renderer and camera (the model's ``track`` camera, or one following the
    torso); ValueError in one line when no OpenGL platform can render."""
    import mujoco

    try:
        renderer = mujoco.Renderer(model, *size)
    except Exception as e:  # no display, no EGL/OSMesa: mujoco raises several kinds
        raise ValueError(
            f"cannot render ({type(e).__name__}: {str(e).splitlines()[0] if str(e) else ''}); "
            "install an offscreen OpenGL (EGL or OSMesa) or set MUJOCO_GL"
        ) from None
    if mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, "track") >= 0:
        return renderer, "track"
    camera = mujoco.MjvCamera()
    camera.type = mujoco.mjtCamera.mjCAMERA_TRACKING
    camera.trackbodyid, camera.elevation = 1, -15.0
    camera.distance = 4.0 if model.nbody < 2 else max(1.0, 3.0 * float(model.stat.extent))
    return renderer, camera


def check_video_path(path: Path) -> Path:
    """``path`` if a video can be written there (suffix and folder), else a one-line ValueError."""
    if path.suffix.lower() not in VIDEO_SUFFIXES:
        raise ValueError(
            f"video {path} has suffix {path.suffix!r}; allowed: {', '.join(VIDEO_SUFFIXES)}"
        )
    return check_writable(path)


def check_writable(path: Path) -> Path:
    """``path`` if its folder exists (it is made) and is writable, else a ValueError."""
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise ValueError(f"cannot write {path}: {e.strerror or e}") from None
    if not os.access(path.parent, os.W_OK | os.X_OK):
        raise ValueError(f"cannot write {path}: {path.parent} is not a writable folder")
    return path


def write_video(path: Path, frames, fps: int = 20) -> Path:
    """Write frames as an animated GIF (or MP4 where imageio's ffmpeg plugin exists)."""
    import imageio.v3 as iio

    from cpgjax import io

    ext = check_video_path(path).suffix.lower()
    data = iio.imwrite(
        "<bytes>",
        np.stack(frames),
        extension=ext,
        **({"duration": 1000 / fps, "loop": 0} if ext == ".gif" else {"fps": fps}),
    )
    return io.write_bytes(path, data)


def write_strip(path: Path, frames, n: int = 8, stride: int = 2, title: str = "") -> Path:
    """A strip of ``n`` frames ``stride`` apart from mid-episode (the paper's Fig. 4), PNG."""
    from cpgjax import io, plots

    start = max(0, min(len(frames) // 2, len(frames) - n * stride))
    idx = [min(start + i * stride, len(frames) - 1) for i in range(n)]
    fig, axes = plots.figure(1, n, figsize=(2.0 * n, 1.8))
    for ax, i in zip(np.atleast_1d(axes), idx, strict=True):
        ax.imshow(frames[i])
        ax.set_axis_off()
    if title:
        fig.suptitle(title)
    io.write_figure(path, fig)
    return path


def _parser() -> argparse.ArgumentParser:
    from cpgjax import cli
    from cpgjax.algorithms import registry

    ap = argparse.ArgumentParser(
        prog="python -m cpgjax.replay",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    ap.add_argument("run_dir", type=Path, help="a finished run folder (python -m cpgjax.run --out)")
    ap.add_argument(
        "--algorithm", choices=list(registry.STRATEGIES), default="ea", help="default: ea"
    )
    cli.add_node(ap, _options(), none="the run's")
    ap.add_argument(
        "--video", type=Path, nargs="?", const=True, default=None,
        help="write a .gif or .mp4 of the gait (default path: RUN_DIR/gait_<algorithm>.gif)",
    )  # fmt: skip
    ap.add_argument(
        "--strip", type=Path, nargs="?", const=True, default=None,
        help="write a PNG strip of frames (default path: RUN_DIR/strip_<algorithm>.png)",
    )  # fmt: skip
    return ap


def _checked(args: argparse.Namespace) -> argparse.Namespace:
    """The arguments with the settings checked (a UsageError naming a bad one) and the
    output paths resolved."""
    from cpgjax import cli

    args.options = cli.read_node(args, _options())
    if args.video is True:
        args.video = args.run_dir / f"gait_{args.algorithm}.gif"
    if args.strip is True:
        args.strip = args.run_dir / f"strip_{args.algorithm}.png"
    if args.video is not None:
        check_video_path(args.video)
    if args.strip is not None:
        check_writable(args.strip)
    return args


def main(argv=None) -> int:
    interrupts.install()
    # before the parser, whose settings node imports mujoco: mujoco reads MUJOCO_GL when
    # it is imported (an offscreen platform set later is not seen)
    headless_gl()
    args = _parser().parse_args(argv)
    from cpgjax import io

    return io.exit_code("cpgjax.replay", lambda: _main(args))


def _main(args: argparse.Namespace) -> int:
    args = _checked(args)
    o = args.options
    theta, member = load_policy(args.run_dir, args.algorithm, o.seed_index)
    render = o.every if (args.video or args.strip) else 0
    steps = member.steps if o.steps is None else o.steps
    text = f"cpgjax.replay: {member.label} seed index {o.seed_index}: stepping {member.morph.name}"
    text += f" for {steps} steps"
    r = replay(theta, member, cpg_set=o.cpg_set, noise_sigma=o.noise_sigma, key=o.key,
               render_every=render, steps=o.steps,
               started=lambda: print(text, file=sys.stderr, flush=True))  # fmt: skip
    print(f"{member.label} seed index {o.seed_index}, CPG set {o.cpg_set}")
    client = f"Gymnasium {r.gym_id}" if r.gym_id else "MuJoCo (mj_step)"
    print(f"  {client} return: {r.gym_return:.4f} ({r.steps} steps)")
    print(f"  cpgjax return: {r.cpgjax_return:.4f}")
    speed = r.distance / (r.steps * r.dt)
    print(f"  distance {r.distance:.2f} m, mean velocity {speed:.2f} m/s")
    if args.video:
        print(f"  video: {write_video(args.video, r.frames)}")
    if args.strip:
        print(f"  frames: {write_strip(args.strip, r.frames, title=member.label)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
