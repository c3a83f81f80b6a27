#!/usr/bin/env python3
"""Compile the generated derivatives at several optimisation levels; print compile and run times.

    python scripts/codegen_flags.py [--belief isotropic] [--flags -O0 -O1 -O2 -O3] [--repeats 30] [--json FILE]

Each level is compiled in a fresh temporary cache (so nothing is reused).  Run time is the median
over repeats of one batched evaluation of `stage_derivatives` and `lagrangian_hessian` along a
whole trajectory (N = 150), called on CasADi DM inputs so that numpy conversions are not timed.
"""
import argparse
import json
import statistics
import sys
import tempfile
import time
from pathlib import Path

import casadi as ca
import numpy as np

from eyehand_casadi.codegen import compile_functions
from eyehand_casadi.config import load_config
from eyehand_casadi.pipeline.settings import model_parameters, scene
from eyehand_casadi.ocp import COMPILED_FUNCTIONS, batched_functions
from eyehand_casadi.problem import build_problem


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--belief", default="isotropic", choices=("isotropic", "diagonal", "full"))
    ap.add_argument("--flags", nargs="+", default=["-O0", "-O1", "-O2", "-O3"])
    ap.add_argument("--N", type=int, default=150)
    ap.add_argument("--repeats", type=int, default=30)
    ap.add_argument("--json", default=None)
    args = ap.parse_args(argv)
    cfg = load_config(None, [f"horizon.N={args.N}"])
    prob = build_problem(model_parameters(cfg), scene(cfg), args.N, args.belief)
    ocp = prob.ocp
    U = np.random.default_rng(0).normal(scale=0.005, size=(args.N, 6))
    X, _ = ocp.rollout(U)
    Xd, Ud, Ld = ca.DM(X[:-1].T), ca.DM(U.T), ca.DM(X[1:].T)

    def run_time(funs):
        b = batched_functions(funs, args.N)
        sd, lh = b["stage_derivatives_map"], b["lagrangian_hessian_map"]
        times = []
        for _ in range(args.repeats):
            t0 = time.perf_counter()
            sd(Xd, Ud)
            lh(Xd, Ud, Ld)
            times.append(time.perf_counter() - t0)
        return statistics.median(times)

    per_stage = {k: ocp.functions[k] for k in COMPILED_FUNCTIONS}
    rows = [{"flags": "virtual machine", "compile_s": 0.0, "so_bytes": 0, "eval_ms": 1e3 * run_time(per_stage)}]
    for flags in args.flags:
        with tempfile.TemporaryDirectory() as cache:
            funs, info = compile_functions(per_stage, ocp.name, flags=flags, cache_dir=cache, log=lambda m: None)
            if not info.compiled:
                print(f"{flags}: {info.message}", file=sys.stderr)
                continue
            rows.append({"flags": flags, "compile_s": info.build_time_s, "so_bytes": Path(info.library).stat().st_size,
                         "eval_ms": 1e3 * run_time(funs)})
    print(f"belief {args.belief}, N = {args.N}: one batched evaluation of stage_derivatives + lagrangian_hessian")
    print(f"{'flags':>16} {'compile [s]':>12} {'library [kB]':>13} {'eval [ms]':>10}")
    for r in rows:
        print(f"{r['flags']:>16} {r['compile_s']:12.2f} {r['so_bytes'] / 1e3:13.0f} {r['eval_ms']:10.3f}")
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=2))


if __name__ == "__main__":
    main()
