#!/usr/bin/env python3
"""Compare DDP with Ipopt and fatrop on a config: cold solves from the best DDP start, the KKT
residuals of the NLP at the DDP solution, and the polish warm started from it.

    python scripts/compare_solvers.py --config configs/default.yaml [--set KEY=VALUE ...] [--out DIR]

Writes DIR/comparison.json; exits 0 iff every solver agrees with DDP (the `eyehand-compare` verdict).
"""
import sys

from eyehand_casadi.cli import compare_main

if __name__ == "__main__":
    argv = sys.argv[1:]
    if "--solvers" not in argv:
        argv += ["--solvers", "ipopt", "fatrop"]
    sys.exit(compare_main(argv))
