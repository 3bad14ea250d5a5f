"""The C engine on bodies whose episodes end early: stopped at the end against simulated to it.

For each experiment it draws the trainer's own initial controllers (its weight draw, CPG sets
and noise), makes their episodes and times ``Simulator.terms`` twice on the same batch:
every episode simulated to its last step (``stop_ended=False``, as before the C engine
stopped them) and stopped after the call of ``STRIDE`` env steps in which it ended.  Both
must give the same terms bit for bit; the script checks it.

    python ended_episodes.py        # walker2d_nominal and ant_nominal, 300 episodes
    python ended_episodes.py --experiments walker2d_alternating_noisy --batch 600
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import physics_throughput as pt

from cpgjax import experiments
from cpgjax.physics import mujoco_c


def episodes(name: str, batch: int, steps: int):
    """Actions and reset states of ``batch`` initial controllers of experiment ``name``."""
    ec = experiments.config(name, "ea", steps=steps, backend="mujoco").eval_config
    ep = pt.trainer_episodes(ec, batch)
    acts, qp, qv = (np.asarray(x, np.float64) for x in (ep.actions, ep.qpos0, ep.qvel0))
    nq, nv = qp.shape[-1], qv.shape[-1]
    return ec.morph, (acts.reshape(-1, *acts.shape[-2:]), qp.reshape(-1, nq), qv.reshape(-1, nv))


def best_of(fn, repeats: int) -> tuple[float, np.ndarray]:
    best, out = float("inf"), None
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t0)
    return best, out


def main(argv=None) -> list[dict]:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--experiments", nargs="+", default=["walker2d_nominal", "ant_nominal"])
    ap.add_argument("--batch", type=int, default=300, help="episodes per call (default 300)")
    ap.add_argument("--steps", type=int, default=1000, help="episode length (default 1000)")
    ap.add_argument("--repeats", type=int, default=2)
    args = ap.parse_args(argv)
    print(
        f"# mujoco C engine, {mujoco_c.num_threads()} threads | {args.batch} episodes x "
        f"{args.steps} steps, the trainer's initial controllers | {time.strftime('%Y-%m-%d')}"
    )
    print("| experiment | mean steps until ended | to the last step s | stopped s | speed-up |")
    print("|---|---|---|---|---|")
    rows = []
    for name in args.experiments:
        morph, (acts, qp, qv) = episodes(name, args.batch, args.steps)
        whole = mujoco_c.Simulator(morph, stop_ended=False)
        stopped = mujoco_c.Simulator(morph)
        s_whole, want = best_of(lambda: whole.terms(acts, qp, qv), args.repeats)  # noqa: B023
        s_stop, got = best_of(lambda: stopped.terms(acts, qp, qv), args.repeats)  # noqa: B023
        np.testing.assert_array_equal(got, want)  # the same terms, bit for bit
        row = dict(experiment=name, steps=float(np.mean(got[2])), whole=s_whole, stopped=s_stop)
        rows.append(row)
        print(
            f"| {name} | {row['steps']:.0f} | {s_whole:.2f} | {s_stop:.2f} | "
            f"{s_whole / s_stop:.1f}x |",
            flush=True,
        )
    return rows


if __name__ == "__main__":
    main()
