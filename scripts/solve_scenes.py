#!/usr/bin/env python3
"""Solve the scenes through eyehand-sweep (sweeps/scenes.yaml) and write its report: a thin wrapper.

    python scripts/solve_scenes.py [--out runs/scenes] [--docs] [--workers K | --scheduler ADDRESS]

The same as `eyehand-sweep sweeps/scenes.yaml --out DIR --resume` (cells already solved in DIR
from the same config are kept) followed by `eyehand-sweep report DIR [--docs]` (with --docs the
gallery and tables also go to docs/figures/ and the table into its page of docs/results/).
"""
import sys

sys.path.insert(0, __import__("os").path.dirname(__file__))
from sweep_wrapper import run  # noqa: E402

if __name__ == "__main__":
    sys.exit(run("scenes", sys.argv[1:]))
