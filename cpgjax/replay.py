"""Replay a trained policy in the real client: Gymnasium's own environment of its body.

The run's morphology names it (``HalfCheetah-v5``, ``Ant-v5`` or ``Walker2d-v5``).

``python -m cpgjax.replay RUN_DIR`` loads a run's best policy, builds one episode's
actions and initial state exactly as training does (same key: same warm-up, noise and
reset), steps Gymnasium's environment with ``env.step`` and prints the return Gymnasium
reports next to the one cpgjax computed.  ``--video gait.gif`` (or ``.mp4``) and
``--strip frames.png`` render the gait offscreen (set ``MUJOCO_GL=egl`` or ``osmesa``
on a machine without a display).
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
from pathlib import Path

import numpy as np


@dataclasses.dataclass
class Replay:
    gym_return: float
    cpgjax_return: float
    frames: list  # RGB arrays, when rendering was asked for
    distance: float  # forward displacement in metres (Gymnasium)
    steps: int = 0  # steps Gymnasium ran before it terminated the episode (or all)
    gym_id: str = ""


def load_policy(run_dir: Path, algorithm: str, seed_index: int):
    """``(theta [D], experiment name, steps, morphology or None)`` of a run's best policy."""
    from cpgjax import io

    cfg_path = run_dir / "config.json"
    params_path = run_dir / f"best_params_{algorithm}.npz"
    for p in (cfg_path, params_path):
        if not p.exists():
            raise ValueError(f"{p} does not exist; expected a finished cpgjax run folder")
    cfg = io.read_json(cfg_path)
    thetas = io.read_npz(params_path, ("theta",))["theta"]
    if thetas.ndim != 2 or thetas.shape[0] < 1 or not np.issubdtype(thetas.dtype, np.floating):
        raise io.BadFile(f"{params_path}: theta has shape {thetas.shape}; expected [seeds, D]")
    if not 0 <= seed_index < len(thetas):
        raise ValueError(
            f"--seed-index={seed_index} is out of range; allowed: 0..{len(thetas) - 1}"
        )
    steps = cfg.get("steps") or 1000
    return thetas[seed_index], cfg["experiment"], int(steps), cfg.get("morphology")


def replay(
    theta: np.ndarray,
    experiment: str,
    algorithm: str,
    *,
    steps: int = 1000,
    cpg_set: str = "nominal",
    noise_sigma: float | None = None,
    key: int = 0,
    render_every: int = 0,
    size: tuple[int, int] = (240, 320),
    morphology: str | None = None,
) -> Replay:
    """Drive the body's Gymnasium environment with the policy; compare with cpgjax's return."""
    import gymnasium as gym
    import jax
    import jax.numpy as jnp

    from cpgjax import cpg, evaluate, experiments, physics

    exp = experiments.get(experiment)
    if cpg_set not in cpg.SET_NAMES:
        raise ValueError(f"unknown CPG set {cpg_set!r}; allowed: {', '.join(cpg.SET_NAMES)}")
    ec = dataclasses.replace(
        exp.eval_config(algorithm, steps=steps, backend="mujoco", morphology=morphology),
        cpg_sets=cpg.SET_NAMES,
        noise_sigma=exp.noise_sigma if noise_sigma is None else noise_sigma,
    )
    theta = jnp.asarray(theta, jnp.float32)[None]
    ep = evaluate.episodes(
        ec, theta, jax.random.key(key), jnp.array([cpg.SET_NAMES.index(cpg_set)])
    )
    morph = ec.morph
    ours = float(
        physics.episode_return(ep.actions, ep.qpos0, ep.qvel0, morph=morph, backend="mujoco")[0]
    )

    with physics.captured_warnings():  # gymnasium compiles the same XML: same deprecation note
        env = gym.make(morph.gym_id)
    env.reset(seed=key)
    env.unwrapped.set_state(
        np.asarray(ep.qpos0[0], np.float64), np.asarray(ep.qvel0[0], np.float64)
    )
    x0 = float(env.unwrapped.data.qpos[0])
    renderer = None
    frames = []
    if render_every:
        import mujoco

        model = env.unwrapped.model
        renderer = mujoco.Renderer(model, *size)
        has_track = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, "track") >= 0
        camera = "track" if has_track else mujoco.MjvCamera()
        if not has_track:  # follow the torso from the side
            camera.type = mujoco.mjtCamera.mjCAMERA_TRACKING
            camera.trackbodyid, camera.distance, camera.elevation = 1, 4.0, -15.0
    total, survived = 0.0, 0
    for t, a in enumerate(np.asarray(ep.actions[0])):
        _, r, terminated, _, _ = env.step(a)
        total += float(r)
        survived += 1
        if renderer is not None and t % render_every == 0:
            renderer.update_scene(env.unwrapped.data, camera=camera)
            frames.append(renderer.render().copy())
        if terminated:
            break
    distance = float(env.unwrapped.data.qpos[0]) - x0
    if renderer is not None:
        renderer.close()
    env.close()
    return Replay(total, ours, frames, distance, survived, morph.gym_id)


def write_video(path: Path, frames, fps: int = 20) -> Path:
    """Write frames as an animated GIF (or MP4 where imageio's ffmpeg plugin exists)."""
    import imageio.v3 as iio

    from cpgjax import io

    ext = path.suffix.lower()
    if ext not in (".gif", ".mp4"):
        raise ValueError(f"video {path} has suffix {ext!r}; allowed: .gif, .mp4")
    data = iio.imwrite(
        "<bytes>",
        np.stack(frames),
        extension=ext,
        **({"duration": 1000 / fps, "loop": 0} if ext == ".gif" else {"fps": fps}),
    )
    return io.write_bytes(path, data)


def write_strip(path: Path, frames, n: int = 8, stride: int = 2, title: str = "") -> Path:
    """A strip of ``n`` frames ``stride`` apart from mid-episode (the paper's Fig. 4), PNG."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from cpgjax import io

    start = max(0, min(len(frames) // 2, len(frames) - n * stride))
    idx = [min(start + i * stride, len(frames) - 1) for i in range(n)]
    fig, axes = plt.subplots(1, n, figsize=(2.0 * n, 1.8))
    for ax, i in zip(np.atleast_1d(axes), idx, strict=True):
        ax.imshow(frames[i])
        ax.set_axis_off()
    if title:
        fig.suptitle(title)
    io.write_figure(path, fig)
    plt.close(fig)
    return path


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(
        prog="python -m cpgjax.replay",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    ap.add_argument("run_dir", type=Path, help="a finished run folder (python -m cpgjax.run --out)")
    from cpgjax.algorithms import registry

    ap.add_argument(
        "--algorithm", choices=list(registry.STRATEGIES), default="ea", help="default: ea"
    )
    ap.add_argument("--seed-index", type=int, default=0, help="which seed's policy (default: 0)")
    ap.add_argument(
        "--cpg-set", default="nominal", help="nominal, medium or high (default: nominal)"
    )
    ap.add_argument(
        "--noise", type=float, default=None, help="signal noise sigma (default: the experiment's)"
    )
    ap.add_argument("--key", type=int, default=0, help="episode randomness (default: 0)")
    ap.add_argument("--video", type=Path, default=None, help="write a .gif or .mp4 of the gait")
    ap.add_argument("--strip", type=Path, default=None, help="write a PNG strip of frames")
    ap.add_argument("--every", type=int, default=3, help="render every N steps (default: 3)")
    args = ap.parse_args(argv)
    try:
        if args.noise is not None and args.noise < 0:
            raise ValueError(f"--noise={args.noise} is out of range; allowed: >= 0")
        if args.every < 1:
            raise ValueError(f"--every={args.every} is out of range; allowed: >= 1")
        theta, exp, steps, body = load_policy(args.run_dir, args.algorithm, args.seed_index)
        render = args.every if (args.video or args.strip) else 0
        r = replay(
            theta,
            exp,
            args.algorithm,
            steps=steps,
            cpg_set=args.cpg_set,
            noise_sigma=args.noise,
            key=args.key,
            render_every=render,
            morphology=body,
        )
    except ValueError as e:
        print(f"cpgjax.replay: error: {e}", file=sys.stderr)
        return 2
    print(
        f"{exp}/{args.algorithm} seed index {args.seed_index}, CPG set {args.cpg_set}, "
        f"{steps} steps"
    )
    from cpgjax import morphologies

    dt = morphologies.get(body or "half_cheetah").dt
    print(f"  Gymnasium {r.gym_id} return: {r.gym_return:.4f} ({r.steps} steps)")
    print(f"  cpgjax return: {r.cpgjax_return:.4f}")
    print(f"  distance {r.distance:.2f} m, mean velocity {r.distance / (r.steps * dt):.2f} m/s")
    if args.video:
        print(f"  video: {write_video(args.video, r.frames)}")
    if args.strip:
        print(f"  frames: {write_strip(args.strip, r.frames, title=f'{exp} / {args.algorithm}')}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
