"""The runs that decide the paper's claims under both readings of its protocol.

    python experiments/protocols.py [--seeds 10] [--out runs/protocols] [--only NAME,...]
                                    [--list] [any option of cpgjax.run, e.g. --backend]

Each run is ``python -m cpgjax.run`` with the flags below into ``OUT/NAME``; a run that
already has a folder is resumed (``--resume``), so the grid can be spread over several
sessions or machines and stopped at any time. ``python -m cpgjax.report OUT/NAME`` (or
``experiments/protocols_report.py``) reads them afterwards.

Where the paper's text and its authors' code differ (docs/results.md): noise on the
signal or in the oscillator's state; a CPG set per evaluation or per individual; the
paper's EA mutation (10 %, sigma 0.01) or the authors' committed one (20 %, 0.02).
"""

from __future__ import annotations

import argparse
import os
import sys

from cpgjax.run import main as run_main

# name: (experiment, algorithms, extra flags)
RUNS: dict[str, tuple[str, str, tuple[str, ...]]] = {
    # the noise claim (Fig. 7): PI^BB "fails to achieve any meaningful locomotion"
    "noisy_signal": ("alternating_noisy", "both", ("--noise", "signal")),
    "noisy_state": ("alternating_noisy", "both", ("--noise", "state")),
    # Fig. 6: one set per evaluation, or per individual (kept by survivors)
    "alternating_evaluation": ("alternating", "both", ("--cpg-assignment", "evaluation")),
    "alternating_individual": ("alternating", "both", ("--cpg-assignment", "individual")),
    # Fig. 5b: the authors' EA runs went on to about 1000 generations
    "nominal_1000": ("nominal", "both", ("--generations", "1000")),
    # Fig. 5a: the paper's mutation and the authors' committed fixed-centre setting
    "fixed_paper_mutation": ("nominal_fixed", "ea", ()),
    "fixed_authors_mutation": (
        "nominal_fixed",
        "ea",
        ("--mutation-fraction", "0.2", "--mutation-sigma", "0.02"),
    ),
    # everything as the authors' code does it
    "noisy_authors_code": ("alternating_noisy", "both", ("--protocol", "authors-code")),
}


def command(name: str, out: str, seeds: int, extra: list[str]) -> list[str]:
    """The ``cpgjax.run`` arguments of one run of the grid."""
    experiment, algorithms, flags = RUNS[name]
    folder = os.path.join(out, name)
    args = [experiment, "--algorithm", algorithms, "--seeds", str(seeds), "--out", folder]
    if os.path.exists(os.path.join(folder, "config.json")):
        args.append("--resume")
    return [*args, *flags, *extra]


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--seeds", type=int, default=10)
    p.add_argument("--out", default=os.path.join("runs", "protocols"))
    p.add_argument("--only", default=",".join(RUNS), help="comma-separated run names")
    p.add_argument("--list", action="store_true", help="print the commands and stop")
    args, extra = p.parse_known_args(argv)
    names = [n for n in args.only.split(",") if n]
    unknown = [n for n in names if n not in RUNS]
    if unknown:
        p.error(f"unknown run {unknown[0]!r}; allowed: {', '.join(RUNS)}")
    for name in names:
        argv_run = command(name, args.out, args.seeds, extra)
        print("python -m cpgjax.run " + " ".join(argv_run), flush=True)
        if not args.list:
            rc = run_main(argv_run)
            if rc:
                return rc
    return 0


if __name__ == "__main__":
    sys.exit(main())
