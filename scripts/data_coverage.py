"""Coverage of the comparison's lead intervals on synthetic data with a known difference.

    python scripts/data_coverage.py [--sets 200] [--subjects 8] [--trials 3] [--rate 250] [--bootstrap 500]

Draws data sets (eyehand_casadi.recordings.synthetic) whose population mean lead differs from the
shipped model plan's (examples/model_default) by +0.05 s (right gate) and -0.03 s (left gate),
and prints, per gate, how often the bootstrap interval covered the true difference, with the
Wilson interval of that coverage.
"""
from __future__ import annotations

import argparse
import dataclasses
import time
from pathlib import Path

from eyehand_casadi.config import load_config
from eyehand_casadi.pipeline.settings import recording_settings, scene
from eyehand_casadi.recordings.compare import model_result
from eyehand_casadi.recordings.format import read_metadata
from eyehand_casadi.recordings.validation import lead_interval_coverage
from eyehand_casadi.runs import read_solution
from eyehand_casadi.simulation.outcomes import wilson_interval

ROOT = Path(__file__).resolve().parents[1]
DIFFERENCE_S = {"right": 0.05, "left": -0.03}


def coverage(sets: int, subjects: int, trials: int, rate: float, bootstrap: int, seed: int = 0) -> dict:
    run = ROOT / "examples" / "model_default"
    cfg = load_config(run / "config.yaml")
    sol = read_solution(run / "solution.npz", "run", {}, ("t", "mean"))
    meta = read_metadata(ROOT / "examples" / "synthetic_subjects")
    settings = dataclasses.replace(recording_settings(load_config(None)), bootstrap=bootstrap)
    m0 = scene(cfg).initial_mean()
    meta = type(meta)(**{**meta.__dict__, "sampling_rate_hz": rate})
    model = model_result(sol["t"], sol["mean"], m0, meta, settings)
    out = lead_interval_coverage(m0, model, DIFFERENCE_S, sets, subjects, trials, rate, settings, seed)
    out["wilson"] = {g: wilson_interval(k, sets) for g, k in out["covered"].items()}
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sets", type=int, default=200)
    ap.add_argument("--subjects", type=int, default=8)
    ap.add_argument("--trials", type=int, default=3)
    ap.add_argument("--rate", type=float, default=250.0)
    ap.add_argument("--bootstrap", type=int, default=500)
    ap.add_argument("--seed", type=int, default=0)
    a = ap.parse_args()
    t0 = time.perf_counter()
    out = coverage(a.sets, a.subjects, a.trials, a.rate, a.bootstrap, a.seed)
    for g, k in out["covered"].items():
        lo, hi = out["wilson"][g]
        print(f"{g} gate: true difference {DIFFERENCE_S[g]:+.3f} s, mean estimate {out['mean_estimate_s'][g]:+.4f} s "
              f"(SD {out['sd_estimate_s'][g]:.4f}); covered in {k} of {a.sets} sets = {k / a.sets:.3f}, Wilson 95% [{lo:.3f}, {hi:.3f}]")
    print(f"{time.perf_counter() - t0:.1f} s")


if __name__ == "__main__":
    main()
