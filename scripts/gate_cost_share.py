"""How much of the gate cost on a plan the belief carries, against the obstacle size alone.

Sums the gate cost (model.costs.gate_cost) along a plan's nominal belief trajectory twice: with the
belief's covariance (the planner's cost), and with every covariance dropped (certainty
equivalence: only cost.obstacle_variance, the obstacle's size, smooths it).  The difference is
what the belief's uncertainty adds.  Prints both, per gate's hand and in total.

    .venv/bin/python scripts/gate_cost_share.py RUN_DIR [--set KEY=VALUE ...]   # RUN_DIR/solution.npz, config.yaml
"""
from __future__ import annotations

import argparse
from pathlib import Path

import casadi as ca
import numpy as np

from eyehand_casadi import config as config_mod
from eyehand_casadi.model.belief import make_representation
from eyehand_casadi.pipeline.settings import model_parameters
from eyehand_casadi.model.costs import gate_cost


def gate_cost_along(cfg: dict, X: np.ndarray, U: np.ndarray, certainty_equivalent: bool) -> float:
    p = model_parameters(cfg)
    rep = make_representation(cfg["belief"])
    s, P, a = ca.SX.sym("s", 17), ca.SX.sym("P", rep.size), ca.SX.sym("a", 6)
    fn = ca.Function("gate", [s, P, a], [gate_cost(s, P, a, rep, p, certainty_equivalent)])
    return float(sum(float(fn(X[k, :17], X[k, 17:], U[k])) for k in range(U.shape[0])))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("run_dir")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    args = ap.parse_args(argv)
    d = Path(args.run_dir)
    cfg = config_mod.load_config(d / "config.yaml", args.set)
    with np.load(d / "solution.npz") as z:
        X, U = z["belief"], z["controls"]
    full = gate_cost_along(cfg, X, U, False)
    size_only = gate_cost_along(cfg, X, U, True)
    print(f"gate cost on the plan: {full:.4e} with the belief, {size_only:.4e} with the obstacle size alone; "
          f"the belief carries {full - size_only:.4e} ({(full - size_only) / full:.1%})")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
