"""What limits success at a gate: the filter's error in the gate's centre against the hand's own
deviation from the estimated centre, at the moment each hand crosses its gate's line.

For each planner of an `eyehand-simulate` run directory (trials.npz), each gate and each trial that
crosses it: e_est = (estimated gate centre - true gate centre) along the true gate, and e_ctl =
(hand - estimated gate centre) along the gate, both at the crossing step, and their sum, the hand's
offset from the true centre.  Prints their RMS and the fraction of crossings whose offset exceeds
the half free gap (centre distance / 2 - obstacle half-width): the error budget of a pass.

    .venv/bin/python scripts/gate_errors.py RUN_DIR [--half-width 0.012]
"""
from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from eyehand_casadi.model import layout

PREFIX = {"belief": "belief", "certainty equivalent": "ce"}


def crossing_errors(z, prefix: str, gate: int, half_width: float) -> dict:
    name, hand, (ia, ib) = layout.GATES[gate]
    X, B, t = z[f"{prefix}_true_states"], z[f"{prefix}_beliefs"], z["t"]
    crossing = z[f"{prefix}_gate_crossing_s"][:, gate]
    rows = np.nonzero(np.isfinite(crossing))[0]
    k = np.clip(np.searchsorted(t, crossing[rows]), 0, len(t) - 1)
    true_c = 0.5 * (X[rows, k, ia:ia + 2] + X[rows, k, ib:ib + 2])
    est_c = 0.5 * (B[rows, k, ia:ia + 2] + B[rows, k, ib:ib + 2])
    along = X[rows, k, ib:ib + 2] - X[rows, k, ia:ia + 2]
    half_free = 0.5 * np.linalg.norm(along, axis=1) - half_width
    e = along / np.linalg.norm(along, axis=1, keepdims=True)
    e_est = np.sum((est_c - true_c) * e, axis=1)
    e_ctl = np.sum((X[rows, k, hand:hand + 2] - est_c) * e, axis=1)
    rms = lambda v: float(np.sqrt(np.mean(v * v))) if v.size else float("nan")  # noqa: E731
    return {"gate": name, "crossings": int(rows.size), "rms_estimate": rms(e_est), "rms_control": rms(e_ctl),
            "rms_offset": rms(e_est + e_ctl), "half_free_gap": float(np.median(half_free)) if rows.size else float("nan"),
            "outside_half_gap": float(np.mean(np.abs(e_est + e_ctl) > half_free)) if rows.size else float("nan")}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("run_dir")
    ap.add_argument("--half-width", type=float, default=0.012)
    args = ap.parse_args(argv)
    with np.load(Path(args.run_dir) / "trials.npz") as z:
        print("| planner | gate | crossings | RMS estimate error | RMS hand - estimate | RMS offset from true centre "
              "| half free gap | offset beyond it |\n|---|---|---|---|---|---|---|---|")
        for label, prefix in PREFIX.items():
            for gate in range(len(layout.GATES)):
                r = crossing_errors(z, prefix, gate, args.half_width)
                print(f"| {label} | {r['gate']} | {r['crossings']} | {r['rms_estimate']:.4f} | {r['rms_control']:.4f} | "
                      f"{r['rms_offset']:.4f} | {r['half_free_gap']:.4f} | {r['outside_half_gap']:.3f} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
