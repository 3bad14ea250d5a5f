"""Kill -9, SIGTERM and Ctrl-C at random moments, then ``--resume``: every run must end with
the uninterrupted numbers.

A tiny run with a checkpoint after every generation (so that many kills land inside a
checkpoint write) is first run uninterrupted.  Each trial starts the same run in a fresh
folder and sends it one signal, picked at random: SIGKILL, SIGTERM or SIGINT, after a
random delay: every other trial anywhere from start-up to the end, the others during
training (a random moment within 3 s of the first checkpoint), where most of the time goes
into checkpoint writes.  A SIGTERM or SIGINT must be honoured: exit code 143 or 130 (0 if
the run had finished), no traceback, no unfinished checkpoint write left, and the folder
resumes at the first try.  Then it resumes it (``--resume``; the plain command again when
the signal came before the run had written anything) until it finishes, and compares its
metrics and best parameters with the uninterrupted run's, bit for bit.  It prints one
line per trial and the tally.

    python benchmarks/kill_trials.py --trials 10
"""

from __future__ import annotations

import argparse
import csv
import random
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ARGS = ["nominal", "--algorithm", "both", "--generations", "40", "--steps", "20", "--seeds", "2",
        "--chunk", "1", "--checkpoint-every", "1", "--eval-episodes", "1", "--quiet",
        "--backend", "mujoco"]  # fmt: skip


SIGNALS = ("SIGKILL", "SIGTERM", "SIGINT")
EXIT_CODES = {"SIGTERM": 143, "SIGINT": 130}


def cli(*args) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-m", "cpgjax.run", *map(str, args)],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
    )


def numbers(out: Path):
    with open(out / "metrics.csv") as f:
        best = [(r["algorithm"], r["seed"], r["generation"], r["best"]) for r in csv.DictReader(f)]
    params = {a: np.load(out / f"best_params_{a}.npz")["theta"] for a in ("ea", "pibb")}
    return best, params


def same(a, b) -> bool:
    return a[0] == b[0] and all(np.array_equal(a[1][k], b[1][k]) for k in a[1])


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--trials", type=int, default=10)
    ap.add_argument("--seed", type=int, default=0, help="of the random kill times")
    args = ap.parse_args(argv)
    rng = random.Random(args.seed)
    root = Path(tempfile.mkdtemp(prefix="cpgjax-kill-"))
    t0 = time.perf_counter()
    ref = root / "reference"
    p = cli(*ARGS, "--out", ref)
    if p.wait() != 0:
        sys.exit(f"reference run failed: {p.stderr.read()[-500:]}")
    duration = time.perf_counter() - t0
    expected = numbers(ref)
    print(f"uninterrupted run: {duration:.1f} s; {args.trials} trials in {root}")
    exact = 0
    for i in range(args.trials):
        out = root / f"trial{i}"
        name = rng.choice(SIGNALS)
        p = cli(*ARGS, "--out", out)
        t_start = time.perf_counter()
        if i % 2:  # during training: soon after the first checkpoint
            while not (out / "checkpoints").exists() and p.poll() is None:
                time.sleep(0.01)
            time.sleep(rng.uniform(0.0, 3.0))
        else:
            time.sleep(rng.uniform(0.5, duration))
        delay = time.perf_counter() - t_start
        finished = p.poll() is not None
        p.send_signal(getattr(signal, name))
        try:
            _, err = p.communicate(timeout=300)
        except subprocess.TimeoutExpired:  # a signal not honoured: end it
            p.kill()
            _, err = p.communicate()
        leftover = list((out / "checkpoints").glob("*.orbax-checkpoint-tmp*"))
        steps = sorted(
            int(s.name) for s in (out / "checkpoints").glob("[0-9]*") if s.name.isdigit()
        )
        where = (
            "finished before the signal" if finished
            else "in a checkpoint write" if leftover
            else f"after checkpoint {steps[-1]}" if steps
            else "before the first checkpoint"
        )  # fmt: skip
        problems = []
        if name != "SIGKILL":  # honoured: its exit code, no traceback, a clean folder
            want = 0 if finished else EXIT_CODES[name]
            if p.returncode != want:
                problems.append(f"exit {p.returncode}, not {want}")
            if "Traceback" in err:
                problems.append("a traceback")
            if leftover:
                problems.append("an unfinished checkpoint write")
        resumes = 0
        while True:
            again = [*ARGS, "--resume"] if (out / "config.json").exists() else ARGS
            q = cli(*again, "--out", out)
            if q.wait() == 0:
                break
            resumes += 1
            if resumes > 2 or name != "SIGKILL":
                problems.append(f"resume failed: {q.stderr.read().strip()[-300:]}")
                break
        ok = not problems and (out / "metrics.csv").exists() and same(numbers(out), expected)
        exact += ok
        code = f"exit {p.returncode}" if name != "SIGKILL" else "killed"
        verdict = "identical" if ok else "DIFFERENT" if not problems else "; ".join(problems)
        print(f"trial {i}: {name:7} at {delay:5.1f} s ({where}; {code}); resumed: {verdict}",
              flush=True)  # fmt: skip
    print(f"{exact} of {args.trials} interrupted runs resumed to the uninterrupted run's exact "
          "numbers")  # fmt: skip
    return 0 if exact == args.trials else 1


if __name__ == "__main__":
    sys.exit(main())
