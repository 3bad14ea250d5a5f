"""Reproduce the paper: every experiment, both algorithms, then the report.

    python experiments/reproduce.py [--seeds N] [--out runs] [any option of cpgjax.run]

The same as ``python -m cpgjax.run all``; the experiments themselves are the typed
configs in ``cpgjax/experiments.py`` (nominal_fixed, nominal, alternating,
alternating_noisy).
"""

import sys

from cpgjax.run import main

if __name__ == "__main__":
    sys.exit(main(["all", *sys.argv[1:]]))
