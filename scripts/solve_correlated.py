#!/usr/bin/env python3
"""Solve the correlated cases through eyehand-sweep (sweeps/correlated.yaml) and write its report: a thin wrapper.

    python scripts/solve_correlated.py [--out runs/correlated] [--set KEY=VALUE ...] [--docs]
                                       [--workers K | --scheduler ADDRESS]

The same as `eyehand-sweep sweeps/correlated.yaml --out DIR --resume [--set ...]` (cells already
solved in DIR from the same config are kept) followed by `eyehand-sweep report DIR [--docs]`: the
five cases of rigid gates and an uncertain registration, correlated.md, correlated.json,
correlated.csv and a plane figure per case (correlated_<case>.png) in DIR; with --docs also in
docs/figures/ and the table into docs/results/correlated.md between `<!-- correlated-table:begin -->` and
`<!-- correlated-table:end -->` (studies/correlated.py, correlated_report).
"""
import sys

sys.path.insert(0, __import__("os").path.dirname(__file__))
from sweep_wrapper import run  # noqa: E402

if __name__ == "__main__":
    sys.exit(run("correlated", sys.argv[1:]))
